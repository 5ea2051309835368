"""agents.run: a training run's files (docs/model.md §4), apart from the learning code: the run directory and
its formats (rundir), how its files are stored (storage), its checkpoint (checkpoint), the files a run writes
while it trains (runfiles), its progress line (progress) and its provenance (provenance)."""
