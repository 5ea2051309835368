"""``duel2d-league quickstart``: the whole pipeline at a small budget, in a few minutes.

A short opponent curriculum (stages of 300, 300 and 3 x 100 episodes), a sweep of ``ppo``
and ``vbrs`` over 2 seeds x 200 episodes against the opponent it made, then the report.
The same steps at full size are ``train-opponent``, ``sweep --preset paper`` and ``report``.
"""

from __future__ import annotations

from pathlib import Path

QUICK_LEAGUE = ["--stage-episodes", "300", "300", "100", "--iterations", "3"]
QUICK_SWEEP = ["--methods", "ppo,vbrs", "--seeds", "2", "--episodes", "200"]


def add_quickstart_parser(subparsers) -> None:
    parser = subparsers.add_parser("quickstart", help="league, sweep and report at a small budget (minutes)",
                                   description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="runs/quickstart", help="output directory (default runs/quickstart)")
    parser.add_argument("--seed", default="0", help="seed of the league (default 0)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(handler=run_quickstart)


def run_quickstart(args) -> int:
    from league.cli import main

    out = Path(args.out)
    quiet = ["--quiet"] if args.quiet else []
    steps = [
        ["train-opponent", "--seed", args.seed, "--out", str(out / "league"), *QUICK_LEAGUE, *quiet],
        ["sweep", "--opponent", str(out / "league" / "opponent.pt"), "--out", str(out / "study"), *QUICK_SWEEP,
         *quiet],
        ["report", str(out / "study")],
    ]
    for step in steps:
        print("duel2d-league " + " ".join(step), flush=True)
        code = main(step)
        if code:
            return code
    print(f"report: {out / 'study' / 'REPORT.md'}")
    return 0
