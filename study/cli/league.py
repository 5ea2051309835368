"""The league's subcommands: ``train-opponent`` (league.curriculum, league.harden_train), ``tournament``
(league.tournament) and ``play`` (league.play)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from agents.methods import TrainError
from agents.run.progress import StatusLine
from agents.run.storage import writable_dir, writable_file
from duel2d.physics import DuelConfig
from duel2d.scripted import SCRIPTED
from league import curriculum, harden, harden_train, play, policy, tournament
from league.config import CurriculumConfig, LeagueConfig
from study.cli.options import config_field, config_option, count, field_type, seed_option

ARENA = DuelConfig()  # the league's commands train and play in configs/duel2d.toml's arena

# --stage-episodes S1 S2 S3: the three budgets of the curriculum it sets, in that order
STAGE_EPISODES = ("stage1_episodes", "stage2_episodes", "selfplay_episodes")
# The [hardening] keys whose value in the source repository's configs/league.toml differs from the built-in one
# (league.harden.HardeningConfig), with that file's value: --help says so.
LEAGUE_TOML_HARDENING = {"rounds": 3, "stop_exploiter_win_rate": 0.5}


def add_train_opponent_parser(subparsers) -> None:
    parser = subparsers.add_parser("train-opponent", help="train the frozen opponent B through the curriculum",
                                   description=(curriculum.__doc__ or "").split("\n\n")[0])
    hardening = harden.HardeningConfig()
    differences = " and ".join(f"{key} = {getattr(hardening, key):g} where that file has {value:g}"
                               for key, value in LEAGUE_TOML_HARDENING.items())
    parser.add_argument("--config", default=None, metavar="TOML",
                        help="curriculum, PPO and hardening settings: a TOML file, every key optional (default: "
                             "the built-in values). Those are the source repository's configs/league.toml (not "
                             f"installed with the package) except in [hardening]: built in, {differences}, so "
                             "without --config (or --rounds) no hardening round runs (docs/model.md §3 as "
                             "published)")
    seed_option(parser)
    parser.add_argument("--out", required=True, metavar="DIR", help="league directory (rerun to resume)")
    built_in = " ".join(str(config_field(CurriculumConfig, key).default) for key in STAGE_EPISODES)
    parser.add_argument("--stage-episodes", type=field_type(CurriculumConfig, STAGE_EPISODES[0]), nargs=3,
                        metavar=("S1", "S2", "S3"), default=None,
                        help="episodes of stage 1, stage 2 and of each self-play iteration (default: the "
                             f"config's; built in {built_in})")
    config_option(parser, CurriculumConfig, "iterations", override="the config's")
    config_option(parser, harden.HardeningConfig, "rounds", override="the config's [hardening] rounds",
                  note=f"; the source repository's configs/league.toml sets {LEAGUE_TOML_HARDENING['rounds']}")
    parser.add_argument("--start-from", default=None, metavar="FILE",
                        help="run only the hardening rounds, from this opponent file, into --out")
    parser.add_argument("--exploiters", nargs="+", default=[], metavar="RUN",
                        help="with --start-from: round 1's exploiters are these finished train-ego runs (seat a, "
                             "against that file; e.g. a sweep group's seedNN directories) instead of fresh ones")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(handler=run_train_opponent)


def run_train_opponent(args: argparse.Namespace) -> int:
    config = LeagueConfig.from_toml(args.config)
    overrides = {} if args.stage_episodes is None else dict(zip(STAGE_EPISODES, args.stage_episodes))
    if args.iterations is not None:
        overrides["iterations"] = args.iterations
    if overrides:
        config = dataclasses.replace(config, curriculum=config.curriculum.replace(**overrides))
    if args.rounds is not None:
        config = dataclasses.replace(config, hardening=config.hardening.replace(rounds=args.rounds))
    if args.exploiters and args.start_from is None:
        raise TrainError("--exploiters needs --start-from: they are exploiters of that opponent file")
    if args.start_from is not None:
        opponent = harden_train.train_hardening(config, args.seed, args.out, args.start_from, quiet=args.quiet,
                                                duel_config=ARENA, exploiters_from=args.exploiters)
    else:
        opponent = curriculum.train_league(config, args.seed, args.out, duel_config=ARENA, quiet=args.quiet)
    print(f"opponent: {opponent}")
    return 0


def add_tournament_parser(subparsers) -> None:
    parser = subparsers.add_parser("tournament", help="round robin of a league's snapshots and scripted partners",
                                   description=(tournament.__doc__ or "").split("\n\n")[0])
    parser.add_argument("league_dir", metavar="LEAGUE",
                        help="a train-opponent output directory (snapshot_NN.pt and hardening rounds' b_NN.pt files)")
    parser.add_argument("--also", nargs="+", action="extend", default=[], metavar="FILE",
                        help="more players: opponent files (or train-ego run directories), e.g. another league's")
    parser.add_argument("--episodes", type=count(1), default=100, help="episodes per pair and seating (default 100)")
    seed_option(parser, "seed of the first match")
    parser.add_argument("--out", default=None, help="output directory (default LEAGUE_DIR/tournament)")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.set_defaults(handler=run_tournament)


def run_tournament(args: argparse.Namespace) -> int:
    players, repeats = tournament.league_players(args.league_dir, ARENA, args.also)  # refused before any game
    for path, name in repeats:
        print(f"{path}: the same network as {name}, which plays for both", file=sys.stderr)
    out = writable_dir(args.out or Path(args.league_dir) / "tournament")  # refused before the games, not after
    status = StatusLine(args.quiet)
    result = tournament.round_robin(players, args.episodes, args.seed, ARENA,
                         progress=lambda done, total: status.write(f"tournament: {done}/{total} pairings played"))
    status.close()
    paths = tournament.write_results(result, out)
    best = result.ranking()[0]
    print(f"strongest: {result.names[best]} (Elo {result.ratings[best]:.0f}); wrote "
          + ", ".join(str(p) for p in paths.values()))
    return 0


def add_mix_parser(subparsers) -> None:
    parser = subparsers.add_parser("mix", help="write a population of opponent files as one opponent (a mixture)",
                                   description=(policy.MixturePolicy.__doc__ or "").split("\n\n")[0])
    parser.add_argument("members", nargs="+", metavar="FILE",
                        help="two or more opponent files (or train-ego run directories), one network each")
    parser.add_argument("--weights", nargs="+", type=float, default=None, metavar="P",
                        help="each member's probability, in order, summing to 1 (default: uniform)")
    parser.add_argument("--out", required=True, type=Path, metavar="FILE", help="the mixture's opponent file")
    parser.set_defaults(handler=run_mix)


def run_mix(args: argparse.Namespace) -> int:
    writable_file(args.out)  # refused before any member is read
    weights = args.weights if args.weights is not None else [1 / len(args.members)] * len(args.members)
    members = [policy.load_policy(m, env_config=ARENA) for m in args.members]
    episodes = sum(int(m.info.get("episodes", 0)) for m in members)
    path = policy.save_mixture(args.out, [(str(m), p.actor) for m, p in zip(args.members, members)], weights,
                               ARENA, stage=max(int(p.info.get("stage", 0)) for p in members),
                               episodes=episodes)
    identity = policy.MixturePolicy([p.actor for p in members], weights).weights_sha256
    print(f"wrote {path}: {len(members)} members, weights {', '.join(f'{w:g}' for w in weights)}; "
          f"opponent sha256 {identity}")
    return 0


def add_play_parser(subparsers) -> None:
    parser = subparsers.add_parser("play", help="watch or tally duels between scripted or trained policies",
                                   description=play.__doc__)
    parser.add_argument("--episodes", type=count(1), default=5, help="number of episodes (default 5)")
    seed_option(parser, "seed of the first episode and of the policies")
    policies = (f"{', '.join(SCRIPTED)}, an opponent file, or a train-ego run directory (its final actor); "
                "a team run on either side plays the team duels, the other side lifted onto each member")
    parser.add_argument("--a", dest="policy_a", default="chase", metavar="POLICY",
                        help=f"seat a's policy: one of {policies} (default chase)")
    parser.add_argument("--b", dest="policy_b", default="random", metavar="POLICY",
                        help="seat b's policy, the same choices (default random)")
    parser.add_argument("--gif", type=Path, default=None, metavar="PATH.gif",
                        help="also write the episodes as an animated GIF")
    parser.set_defaults(handler=run_play)


def run_play(args: argparse.Namespace) -> int:
    def show(episode: int, outcome: str, steps: int) -> None:
        print(f"episode {episode}: seat a ({args.policy_a}) {outcome} after {steps} steps")

    result = play.play(args.policy_a, args.policy_b, arena=ARENA, episodes=args.episodes, seed=args.seed, gif=args.gif,
                       on_episode=show)
    tally = result.tally
    print(f"seat a ({args.policy_a}) vs seat b ({args.policy_b}): "
          f"{tally['win']} wins, {tally['lose']} losses, {tally['draw']} draws")
    if result.gif is not None:
        print(f"wrote {result.gif}")
    return 0
