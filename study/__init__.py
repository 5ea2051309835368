"""study: the multi-seed study of docs/model.md §4 (grid, sweep, statistics, report, compare, crossplay) and
the ``duel2d-league`` command line over every layer (study.cli)."""
