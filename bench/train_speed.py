"""Training speed of cohorts: env steps/s per core, the update's share of the GEMM rate, SB3, the study's wall time.

Run: ``python bench/train_speed.py`` (single-threaded torch, one core; about ten minutes).

Every cohort trains against an opponent file (``--opponent``, default the published league's,
the study's opponent) with the networks and rollout of docs/model.md §2.6 (5 x 128 ReLU, 16
arenas x 256 steps per run, minibatch 1024, 10 epochs), evaluation off. The baseline is a
cohort of one in fp32: what ``train-ego`` runs, so ten runs of it on one core take ten
times as long as one. Rounds interleave the measured loops
so that machine noise hits all of them alike; figures are medians over rounds.

- ``env steps/s``: iterations (rollout + update) of every run of the cohort, per second.
- ``update``: the matmul FLOPs of one update (forward + backward, unpadded layer shapes)
  over its time, as a fraction of a 2048 x 2048 bf16 GEMM timed in the same process.
- ``sb3 ppo``: SB3's PPO on ``duel2d.EgoEnv`` against the same opponent in a ``DummyVecEnv``
  of 16, the same network sizes and batch.
- ``evaluation``: one evaluation (50 episodes of the untrained policy) alone, and per
  evaluation when a cohort's 10 runs evaluate in one batch.
- ``projection``: the paper preset (80 runs x 20,000 episodes, in cohorts of 10, two at a
  time on two cores) from the measured per-step costs, the episode lengths of a short cohort
  against the opponent and the measured cost of a batched evaluation.

Goals (issue "Cohort training"): a cohort of 10 vbrs >= 5x (at least 2.5x) the baseline's
env steps/s; the update >= 30% of the bf16 GEMM rate; vbrs / ppo <= 1.3 in a cohort; the
paper preset <= 3 hours on two cores.
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import tempfile
import time
from pathlib import Path

import torch
from cohort_speed import gemm_gflops  # bench/, the same GEMM timing
from torch import nn

from agents.cohort import Cohort
from agents.config import TrainConfig
from agents.evaluation import evaluate_together
from agents.methods import EgoConfig, RunSpec
from agents.opponents import opponent_factory
from agents.run.record import RunRecord
from agents.train import train_cohort
from duel2d import ACT_DIM, OBS_DIM
from duel2d.physics import DuelConfig
from league.policy import load_opponent

PAPER_RUNS, PAPER_EPISODES, COHORT, CORES = 80, 20_000, 10, 2

ARENA = DuelConfig()  # the arena every figure is timed in: configs/duel2d.toml's


def net_flops(hp: TrainConfig, rows: int, out_dim: int, backward: bool) -> int:
    """Matmul FLOPs of ``rows`` through a ``hidden_layers`` x ``hidden_units`` MLP (unpadded):
    forward 2 m k n per layer; backward the weight gradients (as many) and the input
    gradients (as many, less the first layer's: observations need none)."""
    widths = [OBS_DIM] + [hp.hidden_units] * hp.hidden_layers + [out_dim]
    layers = [2 * rows * i * o for i, o in zip(widths, widths[1:])]
    forward = sum(layers)
    return forward + (forward + forward - layers[0] if backward else 0)


def update_flops(method: str, hp: TrainConfig) -> int:
    """Matmul FLOPs of one run's update for ppo and vbrs (agents/learner.py, agents/vbrs.py)."""
    n = hp.num_envs * hp.num_steps
    steps = hp.epochs * math.ceil(n / hp.minibatch)
    actor = steps * net_flops(hp, hp.minibatch, 2 * ACT_DIM, True)
    # A TD-fitted critic: fwd + bwd on s and a no-grad V(s') per minibatch; V(s), V(s') before its update.
    critic = steps * (net_flops(hp, hp.minibatch, 1, True) + net_flops(hp, hp.minibatch, 1, False))
    rollout_values = 2 * net_flops(hp, n, 1, False)
    if method == "ppo":
        return actor + critic + rollout_values
    if method == "vbrs":  # V_m likewise, and V_m(s), V_m(s') again after its update
        return actor + 2 * critic + 3 * rollout_values
    raise ValueError(method)


def make_cohort(method: str, hp: TrainConfig, runs: int, opponent: str) -> Cohort:
    config = EgoConfig.from_toml(None)
    cohort = Cohort([RunSpec(method=method, opponent=opponent, seed=s, episodes=10 ** 9) for s in range(runs)],
                    hp, config.method_config(method), ARENA, opponent_factory(opponent, ARENA, load_file=load_opponent))
    cohort.iterate()  # warm-up (it also runs the episode-0 evaluations)
    return cohort


def time_cohort(cohort: Cohort, iterations: int) -> tuple[float, float, float]:
    """Env steps/s of ``iterations`` iterations over all runs, and the median rollout and update seconds."""
    rollouts, updates = [], []
    start = time.perf_counter()
    for _ in range(iterations):
        t0 = time.perf_counter()
        batch = cohort.collector.collect(cohort.learner.actor, cohort.axis)
        t1 = time.perf_counter()
        cohort.learner.update(batch)
        rollouts.append(t1 - t0)
        updates.append(time.perf_counter() - t1)
    rate = iterations * len(cohort.runs) * cohort.hp.num_envs * cohort.hp.num_steps / (time.perf_counter() - start)
    return rate, statistics.median(rollouts), statistics.median(updates)


def make_sb3(hp: TrainConfig, opponent: str):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from duel2d import EgoEnv

    env = DummyVecEnv([lambda i=i: EgoEnv(opponent=load_opponent(Path(opponent), i, ARENA))
                       for i in range(hp.num_envs)])
    model = PPO("MlpPolicy", env, n_steps=hp.num_steps, batch_size=hp.minibatch, n_epochs=hp.epochs,
                learning_rate=hp.actor_lr, gamma=hp.gamma, gae_lambda=hp.gae_lambda, clip_range=hp.clip,
                ent_coef=hp.ent_coef, max_grad_norm=hp.max_grad_norm, seed=0, device="cpu", verbose=0,
                policy_kwargs=dict(net_arch=dict(pi=[hp.hidden_units] * hp.hidden_layers,
                                                 vf=[hp.hidden_units] * hp.hidden_layers),
                                   activation_fn=nn.ReLU))
    model.learn(hp.num_envs * hp.num_steps)  # warm-up
    return model


def time_sb3(model, iterations: int) -> float:
    steps = iterations * model.n_steps * model.n_envs
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def episode_length(opponent: str, episodes: int) -> float:
    """The mean training episode length of a short two-seed ppo cohort against ``opponent``."""
    hp = EgoConfig.from_toml(None).train.replace(eval_every=10 ** 9)
    with tempfile.TemporaryDirectory() as tmp:
        outs = [Path(tmp) / "s0", Path(tmp) / "s1"]
        runs = [RunSpec(method="ppo", opponent=opponent, seed=s, episodes=episodes) for s in (0, 1)]
        train_cohort([RunRecord(run, hp, None, ARENA) for run in runs], outs, quiet=True,
                     make_opponent=opponent_factory(opponent, ARENA, load_file=load_opponent))
        lengths = []
        for out in outs:
            with open(out / "train.csv") as fh:
                lengths += [float(r["episode_length"]) for r in csv.DictReader(fh) if r["episode_length"] != "nan"]
    return statistics.mean(lengths)


def evaluation_seconds(hp: TrainConfig, opponent: str, together: int, repeats: int = 3) -> float:
    """Seconds per evaluation when ``together`` runs' evaluations play in one batch."""
    cohort = Cohort([RunSpec(method="ppo", opponent=opponent, seed=s, episodes=10 ** 9) for s in range(together)],
                    hp, None, ARENA, opponent_factory(opponent, ARENA, load_file=load_opponent))
    actors, times = [cohort.actor(r) for r in range(together)], []
    for i in range(repeats):
        start = time.perf_counter()
        evaluate_together([(actor, i) for actor in actors], cohort.make_opponent, hp, ARENA)
        times.append((time.perf_counter() - start) / together)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=2, help="training iterations per timing")
    parser.add_argument("--opponent", default="results/paper/opponent/opponent.pt",
                        help="opponent of the projection's episode lengths")
    parser.add_argument("--length-episodes", type=int, default=400, help="episodes per seed measuring lengths")
    args = parser.parse_args()
    torch.set_num_threads(1)
    base = EgoConfig.from_toml(None).train.replace(eval_every=10 ** 9)
    bf16 = base.replace(precision="bf16")
    print(f"torch {torch.__version__}, 1 thread; per run {base.num_envs} x {base.num_steps} steps, minibatch "
          f"{base.minibatch}, {base.epochs} epochs, {base.hidden_layers} x {base.hidden_units} ReLU")
    variants = {  # name -> (method, config, runs)
        "ppo fp32 x1": ("ppo", base, 1), "vbrs fp32 x1": ("vbrs", base, 1),
        "ppo bf16 x10": ("ppo", bf16, COHORT), "vbrs fp32 x10": ("vbrs", base, COHORT),
        "vbrs bf16 x10": ("vbrs", bf16, COHORT),
    }
    cohorts = {name: make_cohort(method, hp, runs, args.opponent) for name, (method, hp, runs) in variants.items()}
    sb3 = make_sb3(base, args.opponent)
    rates = {name: [] for name in [*variants, "sb3 ppo"]}
    updates = {name: [] for name in variants}
    rollouts = {name: [] for name in variants}
    fp32_peak, bf16_peak = [], []
    for _ in range(args.rounds):
        fp32_peak.append(gemm_gflops(torch.float32))
        bf16_peak.append(gemm_gflops(torch.bfloat16))
        for name, cohort in cohorts.items():
            rate, rollout_s, update_s = time_cohort(cohort, args.iterations)
            rates[name].append(rate)
            rollouts[name].append(rollout_s)
            updates[name].append(update_s)
        rates["sb3 ppo"].append(time_sb3(sb3, args.iterations))
    fp32_rate, bf16_rate = statistics.median(fp32_peak), statistics.median(bf16_peak)
    print(f"2048 x 2048 GEMM: fp32 {fp32_rate:.0f} GFLOP/s, bf16 {bf16_rate:.0f} GFLOP/s")

    def ratio(a: str, b: str) -> float:
        return statistics.median(x / y for x, y in zip(rates[a], rates[b]))

    for name in rates:
        extra = ""
        if name in variants:
            method, _, runs = variants[name]
            rollout_s, update_s = statistics.median(rollouts[name]), statistics.median(updates[name])
            gflops = runs * update_flops(method, base) / update_s / 1e9
            extra = (f" | rollout {rollout_s:.2f} s, update {update_s:.2f} s per iteration = {gflops:.0f} GFLOP/s = "
                     f"{gflops / bf16_rate:.0%} of bf16 GEMM")
        print(f"{name:>14}: {statistics.median(rates[name]):7.0f} env steps/s{extra}")
    print(f"cohort of 10 vbrs bf16 / 10 runs of vbrs fp32 x1: {ratio('vbrs bf16 x10', 'vbrs fp32 x1'):.2f}x "
          f"(goal >= 5, at least 2.5); fp32 cohort: {ratio('vbrs fp32 x10', 'vbrs fp32 x1'):.2f}x")
    vbrs_over_ppo = ratio("ppo bf16 x10", "vbrs bf16 x10")
    print(f"vbrs / ppo time per env step, cohorts of 10 bf16: {vbrs_over_ppo:.2f}x (goal <= 1.3); "
          f"cohorts of 1 fp32: {ratio('ppo fp32 x1', 'vbrs fp32 x1'):.2f}x")
    print(f"ours ppo (cohort of 10, bf16) / sb3 ppo, per core: {ratio('ppo bf16 x10', 'sb3 ppo'):.2f}x; "
          f"ours ppo (cohort of 1, fp32) / sb3 ppo: {ratio('ppo fp32 x1', 'sb3 ppo'):.2f}x")

    length = episode_length(args.opponent, args.length_episodes)
    eval_alone_s = evaluation_seconds(base, args.opponent, 1)
    eval_s = evaluation_seconds(base, args.opponent, COHORT)
    per_step = {m: 1.0 / statistics.median(rates[f"{m} bf16 x10"]) for m in ("ppo", "vbrs")}
    # vbrs's cost for every run: an upper bound (ppo, pbrs, rnd and bsrs train one critic).
    for label, steps in ((f"L = {length:.0f} (the first {args.length_episodes} episodes against {args.opponent})",
                          length), ("L = 300 (every episode a time-limit draw, the upper bound)", 300.0)):
        train_s = PAPER_RUNS * PAPER_EPISODES * steps * per_step["vbrs"]
        evals_s = PAPER_RUNS * (PAPER_EPISODES // 50 + 1) * eval_s
        total = (train_s + evals_s) / CORES
        print(f"paper preset, {label}: {total / 3600:.1f} h on {CORES} cores of this machine "
              f"(fp32 GEMM {fp32_rate:.0f} GFLOP/s): training {train_s / CORES / 3600:.1f} h + evaluations "
              f"{evals_s / CORES / 3600:.1f} h (goal <= 3 h)")
    print(f"  (an evaluation of the untrained policy against the opponent, 50 episodes: {eval_alone_s:.2f} s alone, "
          f"{eval_s:.2f} s each when {COHORT} runs evaluate in one batch)")


if __name__ == "__main__":
    main()
