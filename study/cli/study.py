"""The study's subcommands: ``sweep`` (study.sweep), ``compare`` (study.compare), ``paired``
(study.paired), ``crossplay`` (study.crossplay) and ``quickstart`` (study.quickstart)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from agents.config import TrainConfig
from agents.methods import METHODS, RunSpec
from agents.vbrs import VBRSConfig
from duel2d.scripted import SCRIPTED
from study import compare, crossplay, paired, quickstart, stats, sweep
from study.cli.options import config_option, count, names, parse_seeds, seed_option
from study.grid import BETA_PREFIX, PRESETS, make_grid
from study.report import crossplay as report_crossplay
from study.text import plural

SWEEP_DESCRIPTION = f"""Run the multi-seed study of docs/model.md §4: one train-ego run per (method, seed), the
seeds of a method trained together as one cohort in one single-threaded process, into OUT/<method>/seedNN/ (the
beta_max sweep of docs/model.md §2.4 as OUT/vbrs-beta<value>/seedNN/; beta_max {VBRSConfig().beta_max:g}, the
config's own, is the plain vbrs run). Rerunning the same command skips finished runs and resumes the others.
Then: duel2d-league report OUT."""


def add_sweep_parser(subparsers) -> None:
    presets = "; ".join(f"{name}: {p.about}" for name, p in PRESETS.items())
    parser = subparsers.add_parser("sweep", help="run the multi-seed study (every method x seed)",
                                   description=SWEEP_DESCRIPTION)
    parser.add_argument("--preset", choices=tuple(PRESETS), default="paper",
                        help=f"the grid (default paper; {presets})")
    parser.add_argument("--opponent", required=True, metavar="{" + ",".join(SCRIPTED) + ",PATH}",
                        help="the frozen opponent of every run: a scripted name or an opponent file")
    parser.add_argument("--out", required=True, metavar="OUT", help="study directory")
    parser.add_argument("--methods", type=names, default=None, metavar="LIST",
                        help="comma-separated groups instead of the preset's: " + ", ".join(METHODS)
                             + f", {BETA_PREFIX}<beta_max>, or an ablation <method>-<key>=<value> (one key of the "
                               "method's table set, e.g. vbrs-l0=0.1); without any, no beta_max sweep")
    parser.add_argument("--seeds", type=parse_seeds, default=None, metavar="N|LIST",
                        help="a count (seeds 0..N-1) or a comma-separated list of seeds (default: the "
                             "preset's)")
    config_option(parser, RunSpec, "episodes", help="training episodes of every run", override="the preset's",
                  show_built_in=False)
    parser.add_argument("--config", default=None, metavar="TOML",
                        help="hyperparameters: a TOML file of train-ego --config's keys (default: the built-in "
                             "values, those of the source repository's configs/ego.toml; configs/ is not "
                             "installed with the package)")
    precisions = ", ".join(f"{name} {p.precision}" for name, p in PRESETS.items())
    config_option(parser, TrainConfig, "precision", override=f"the --config file's, else the preset's: {precisions}",
                  show_built_in=False)
    parser.add_argument("--env-config", default=None, metavar="TOML",
                        help="the arena: a TOML file of duel2d.DuelConfig's keys, every key optional (default: "
                             "the built-in arena of docs/model.md §1), e.g. the source repository's "
                             "configs/misalignment-x5.toml for the reward-weight ablation (configs/ is not "
                             "installed with the package)")
    parser.add_argument("--cohort-size", type=count(1), default=None, metavar="R",
                        help="runs trained together as one computation (default: all the seeds of a method, one "
                             "cohort per method)")
    parser.add_argument("--workers", type=count(1), default=None,
                        help=f"cohorts at a time (default: the CPU count, {os.cpu_count()}; with --ray: the "
                             f"cluster's CPUs)")
    parser.add_argument("--ray", default=None, metavar="auto|local|ADDRESS",
                        help="run as Ray tasks: on the cluster at ADDRESS (auto: the running one) or on a "
                             "Ray started here (local); needs pip install 'duel2d-league[ray]'")
    parser.add_argument("--dry-run", action="store_true", help="list the runs and their state, run nothing")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.set_defaults(handler=run_sweep)


def run_sweep(args: argparse.Namespace) -> int:
    out = Path(args.out)
    grid = make_grid(args.preset, methods=args.methods, seeds=args.seeds, episodes=args.episodes,
                     opponent=args.opponent, config_path=args.config, env_config_path=args.env_config,
                     precision=args.precision)
    print(sweep.opponent_line(grid), flush=True)
    if args.dry_run:
        print("\n".join(sweep.dry_run(grid, out)))
        return 0
    outcome = sweep.run_sweep(grid, out, workers=args.workers, ray=args.ray, quiet=args.quiet,
                              cohort_size=args.cohort_size)
    return sweep.summarize(outcome, len(grid.seeds) * len(grid.groups), out)


def add_compare_parser(subparsers) -> None:
    parser = subparsers.add_parser("compare", help="two studies of one grid against each other, seed by seed",
                                   description=(compare.__doc__ or "").split("\n\n")[0])
    parser.add_argument("a", metavar="STUDY_A", help="a study directory (the baseline)")
    parser.add_argument("b", metavar="STUDY_B", help="a study directory of the same methods and seeds")
    parser.add_argument("--episodes", type=count(1), default=None, metavar="N",
                        help="compare the evaluations up to episode N only (default: all); studies of other "
                             "lengths are then the same grid if both reach N")
    parser.add_argument("--allow-mismatch", action="store_true",
                        help="compare studies that differ in opponent, episodes, precision or config; the output "
                             "lists the differences")
    parser.set_defaults(handler=run_compare)


def run_compare(args: argparse.Namespace) -> int:
    print(compare.compare(args.a, args.b, args.episodes, args.allow_mismatch))
    return 0


def add_paired_parser(subparsers) -> None:
    parser = subparsers.add_parser("paired", help="one seed-paired test of two groups over several studies of one grid",
                                   description=(paired.__doc__ or "").split("\n\n")[0])
    parser.add_argument("studies", nargs="+", metavar="STUDY", help="study directories of one grid")
    parser.add_argument("--method", required=True, help="the group tested, e.g. vbrs")
    parser.add_argument("--baseline", required=True, help="the group it is set against, e.g. ppo-rerun")
    parser.add_argument("--last", type=count(1), default=stats.FINAL_POINTS,
                        help=f"evaluation points averaged into a run's final win rate (default {stats.FINAL_POINTS})")
    parser.add_argument("--out", default=None, metavar="FILE", help="also write the markdown to FILE")
    parser.add_argument("--plot", default=None, metavar="FILE",
                        help="also draw the pairs and their differences into FILE (a PNG)")
    parser.set_defaults(handler=run_paired)


def run_paired(args: argparse.Namespace) -> int:
    runs = paired.pair_runs(args.studies, args.method, args.baseline, args.last)
    text = paired.markdown(runs)
    if args.plot is not None:
        paired.draw_paired(runs, args.plot)
    if args.out is not None:
        Path(args.out).write_text(text)
    print(text, end="")
    return 0


def add_crossplay_parser(subparsers) -> None:
    parser = subparsers.add_parser("crossplay",
                                   help="play a study's final policies against a field of unseen opponents",
                                   description=(crossplay.__doc__ or "").split("\n\n")[0])
    parser.add_argument("study", metavar="STUDY", help="the study directory (the --out of duel2d-league sweep)")
    parser.add_argument("--field", nargs="+", action="extend", default=[], metavar="PATH",
                        help="opponent files, or directories whose *.pt opponent files all play (a league's "
                             "snapshots and hardened Bs); a train-ego run directory plays its actor.pt")
    parser.add_argument("--no-scripted", action="store_true",
                        help=f"leave the scripted policies ({', '.join(SCRIPTED)}) out of the field")
    parser.add_argument("--episodes", type=count(1), default=100, help="games per run and opponent (default 100)")
    seed_option(parser, "seed of the arenas and sampling")
    parser.add_argument("--out", default=None, help="output directory (default STUDY/crossplay)")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.set_defaults(handler=run_crossplay)


def run_crossplay(args: argparse.Namespace) -> int:
    def warn(line: str) -> None:
        print(f"duel2d-league crossplay: {line}", file=sys.stderr)

    result = crossplay.crossplay(args.study, args.field, scripted=not args.no_scripted, episodes=args.episodes,
                                 seed=args.seed, out=args.out, quiet=args.quiet, message=warn)
    report_crossplay.write_crossplay(result)
    games = sum(row.games for row in result.rows)
    print(f"crossplay: {plural(len(result.runs), 'run')} x {plural(len(result.field), 'opponent')}, "
          f"{games:,} games ({plural(result.reused, 'pairing')} of them reused from an earlier run); "
          f"wrote {result.out / crossplay.CSV_FILE}, {report_crossplay.MD_FILE} and {report_crossplay.PNG_FILE}")
    return 0


def add_quickstart_parser(subparsers) -> None:
    parser = subparsers.add_parser("quickstart", help="league, sweep and report at a small budget (about 1.5 minutes)",
                                   description=" ".join((quickstart.__doc__ or "").split("\n\n")[:2]))
    parser.add_argument("--out", default="runs/quickstart", help="output directory (default runs/quickstart)")
    seed_option(parser, "seed of the league")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(handler=run_quickstart)


def run_quickstart(args: argparse.Namespace) -> int:
    return quickstart.quickstart(Path(args.out), args.seed, quiet=args.quiet)
