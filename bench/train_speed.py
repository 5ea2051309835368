"""Training speed: this project's ppo against Stable-Baselines3 PPO, vbrs against ppo, FLOP/s.

Run: ``python bench/train_speed.py`` (single-threaded torch; about five minutes).

All runs train against the stationary opponent with the networks and rollout of docs/model.md §2.6
(5 x 128 ReLU actor and critic, 16 arenas x 256 steps, minibatch 1024, 10 epochs).

- ``ours ppo`` / ``ours vbrs``: ``agents.train.Trainer.iterate`` (rollout + update, no
  evaluation), after one warm-up iteration.
- ``sb3 ppo``: SB3's PPO on ``duel2d.EgoEnv`` in a ``DummyVecEnv`` of 16, ``MlpPolicy`` with
  ``net_arch = dict(pi=[128] * 5, vf=[128] * 5)`` and ReLU (its log-std is state-independent,
  its critic is fitted to GAE returns, so it does somewhat less work per minibatch than ours,
  whose critic bootstraps a fresh masked TD target every minibatch), after one warm-up
  ``learn``.
- ``update FLOP/s``: the matmul FLOPs of one update (forward + backward, counted
  analytically from the layer shapes and checked against torch's FlopCounterMode) over the
  update's time, as a fraction of a 2048 x 2048 fp32 matmul timed in the same process.
- ``projection``: a short vbrs run with its evaluations (``train_ego``), from which the
  wall time of a 20,000-episode run is projected (see ``project``).

Rounds interleave the measured loops so that machine noise hits all of them alike; figures
are medians over rounds. Goals (issue 3): ours >= 1.5x SB3, vbrs <= 1.4x ppo, FLOP/s >= 0.5.
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from pathlib import Path

import torch
from torch import nn

from agents.config import TrainConfig
from agents.methods import EgoConfig, RunSpec
from agents.train import Trainer, train_ego


def matmul_gflops(size: int = 2048, repeats: int = 7) -> float:
    a, b = torch.randn(size, size), torch.randn(size, size)
    a @ b
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - start)
    return 2 * size ** 3 / statistics.median(times) / 1e9


def mlp_flops(net: nn.Module, rows: int, backward: bool) -> int:
    """Matmul FLOPs of ``rows`` through the Linear layers of ``net``: forward (2 m k n per layer),
    plus, with ``backward``, the weight gradients (as many) and the input gradients (as many,
    less the first layer's: observations need none)."""
    linears = [m for m in net.modules() if isinstance(m, nn.Linear)]
    forward = sum(2 * rows * m.in_features * m.out_features for m in linears)
    if not backward:
        return forward
    first = 2 * rows * linears[0].in_features * linears[0].out_features
    return forward + forward + (forward - first)


def update_flops(method: str, learner, hp: TrainConfig) -> int:
    """Matmul FLOPs of one ``learner.update`` for ppo and vbrs (agents/learner.py, agents/vbrs.py)."""
    n = hp.num_envs * hp.num_steps
    steps = hp.epochs * math.ceil(n / hp.minibatch)
    mb = hp.minibatch
    actor = steps * mlp_flops(learner.actor, mb, True)
    # A TD-fitted critic: fwd+bwd on s and a fresh no-grad V(s') per minibatch, and
    # V(s), V(s') over the rollout before its update (GAE) and after it (TD loss).
    critic = steps * (mlp_flops(learner.critic, mb, True) + mlp_flops(learner.critic, mb, False))
    before_after = 4 * mlp_flops(learner.critic, n, False)
    if method == "ppo":
        return actor + critic + before_after
    if method == "vbrs":  # the main critic the same way; V_x only before its update
        return actor + 2 * critic + before_after + 2 * mlp_flops(learner.critic, n, False)
    raise ValueError(method)


def sb3_update_flops(learner, hp: TrainConfig) -> int:
    """Matmul FLOPs of one SB3 PPO update of the same shapes: per minibatch, actor and critic
    fwd + bwd on s (its critic regresses on fixed GAE returns, so no V(s') pass)."""
    steps = hp.epochs * math.ceil(hp.num_envs * hp.num_steps / hp.minibatch)
    return steps * (mlp_flops(learner.actor, hp.minibatch, True) + mlp_flops(learner.critic, hp.minibatch, True))


def counted_flops(learner, batch) -> int:
    from torch.utils.flop_counter import FlopCounterMode
    counter = FlopCounterMode(display=False)
    with counter:
        learner.update(batch)
    return counter.get_total_flops()


def make_trainer(method: str, hp: TrainConfig, seed: int = 0) -> Trainer:
    config = EgoConfig.from_toml(None)
    trainer = Trainer(RunSpec(method=method, opponent="stationary", seed=seed, episodes=10 ** 9), hp,
                      config.method_config(method))
    trainer.iterate()  # warm-up (it also runs the episode-0 evaluation)
    return trainer


def time_ours(trainer: Trainer, iterations: int) -> float:
    """Env steps per second of ``iterations`` training iterations."""
    start = time.perf_counter()
    for _ in range(iterations):
        trainer.iterate()
    return iterations * trainer.hp.num_envs * trainer.hp.num_steps / (time.perf_counter() - start)


def time_rollout_and_update(trainer: Trainer, repeats: int = 2) -> tuple[float, float]:
    """Seconds of one rollout and of one update on it (best of ``repeats``)."""
    rollouts, updates = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        batch = trainer.collector.collect(trainer.learner.actor, trainer.generator)
        rollouts.append(time.perf_counter() - start)
        start = time.perf_counter()
        trainer.learner.update(batch)
        updates.append(time.perf_counter() - start)
    return min(rollouts), min(updates)


def make_sb3(hp: TrainConfig):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from duel2d import EgoEnv

    env = DummyVecEnv([EgoEnv for _ in range(hp.num_envs)])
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


def project(episodes: int, target: int = 20_000) -> None:
    """Time a short vbrs run with evaluations and project a ``target``-episode run from it.

    Wall time = iterations x (seconds per iteration) + evaluations x (seconds per
    evaluation). Iterations = target x L / 4096 for a mean episode length L: taken from the
    short run's last quarter (once it wins, episodes are short; a stronger opponent makes them
    longer) and, as an upper bound, L = 300 (every episode a time-limit draw).
    """
    import csv
    with tempfile.TemporaryDirectory() as tmp:
        hp = EgoConfig.from_toml(None).train
        start = time.perf_counter()
        train_ego(RunSpec(method="vbrs", opponent="stationary", seed=0, episodes=episodes), hp,
                  EgoConfig.from_toml(None).method_config("vbrs"), Path(tmp), quiet=True)
        wall = time.perf_counter() - start
        with open(Path(tmp) / "train.csv") as fh:
            train = list(csv.DictReader(fh))
        with open(Path(tmp) / "eval.csv") as fh:
            evals = list(csv.DictReader(fh))
    iterations = len(train) + 1
    # Split the wall time into iterations and evaluations by timing evaluations alone.
    eval_s = time_evaluations(hp, 3)
    per_iteration = (wall - len(evals) * eval_s) / iterations
    late = [float(r["episode_length"]) for r in train[-max(len(train) // 4, 1):] if r["episode_length"] != "nan"]
    length = statistics.mean(late)
    evaluations = target // hp.eval_every + 1
    print(f"projection from a {episodes}-episode vbrs run vs stationary: {wall:.1f} s wall, {iterations} "
          f"iterations ({per_iteration:.2f} s each), {len(evals)} evaluations ({eval_s:.2f} s each), "
          f"late mean episode length {length:.0f} steps")
    for label, steps_per_episode in ((f"L = {length:.0f} (late length of this run)", length),
                                     ("L = 300 (all time-limit draws, upper bound)", 300.0)):
        total = target * steps_per_episode / (hp.num_envs * hp.num_steps) * per_iteration + evaluations * eval_s
        print(f"  {target}-episode vbrs run, {label}: {total / 60:.0f} min ({total / 3600:.2f} h)")


def time_evaluations(hp: TrainConfig, repeats: int) -> float:
    """Seconds per evaluation of the untrained policy (50 draws of 300 steps: the slowest kind)."""
    from agents.train import evaluate, opponent_factory
    trainer = Trainer(RunSpec(method="vbrs", opponent="stationary", seed=0, episodes=10 ** 9), hp,
                      EgoConfig.from_toml(None).method_config("vbrs"))
    factory = opponent_factory("stationary")
    times = []
    for i in range(repeats):
        start = time.perf_counter()
        evaluate(trainer.learner.actor, factory, i, hp)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=3, help="training iterations per timing")
    parser.add_argument("--projection-episodes", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(1)
    hp = EgoConfig.from_toml(None).train.replace(eval_every=10 ** 9)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread; rollout {hp.num_envs} x {hp.num_steps}, "
          f"minibatch {hp.minibatch}, {hp.epochs} epochs, {hp.hidden_layers} x {hp.hidden_units} ReLU")
    ppo, vbrs, sb3 = make_trainer("ppo", hp), make_trainer("vbrs", hp), make_sb3(hp)
    rates = {"ours ppo": [], "ours vbrs": [], "sb3 ppo": []}
    updates, rollouts = {"ppo": [], "vbrs": []}, {"ppo": [], "vbrs": []}
    peak = []
    for _ in range(args.rounds):
        peak.append(matmul_gflops())
        rates["ours ppo"].append(time_ours(ppo, args.iterations))
        rates["sb3 ppo"].append(time_sb3(sb3, args.iterations))
        rates["ours vbrs"].append(time_ours(vbrs, args.iterations))
        for method, trainer in (("ppo", ppo), ("vbrs", vbrs)):
            rollout_s, update_s = time_rollout_and_update(trainer)
            rollouts[method].append(rollout_s)
            updates[method].append(update_s)
    med = {k: statistics.median(v) for k, v in rates.items()}
    for name, rate in med.items():
        print(f"{name:>10}: {rate:8.0f} env steps/s  (per round: {', '.join(f'{r:.0f}' for r in rates[name])})")
    ratio = statistics.median(a / b for a, b in zip(rates["ours ppo"], rates["sb3 ppo"]))
    cost = statistics.median(a / b for a, b in zip(rates["ours ppo"], rates["ours vbrs"]))
    print(f"ours ppo / sb3 ppo: {ratio:.2f}x  (goal >= 1.5)")
    print(f"vbrs cost / ppo cost (time per env step): {cost:.2f}x  (goal <= 1.4)")
    peak_gflops = statistics.median(peak)
    print(f"2048 x 2048 fp32 matmul: {peak_gflops:.1f} GFLOP/s")
    for method, trainer in (("ppo", ppo), ("vbrs", vbrs)):
        flops = update_flops(method, trainer.learner, hp)
        batch = trainer.collector.collect(trainer.learner.actor, trainer.generator)
        counted = counted_flops(trainer.learner, batch)
        seconds = statistics.median(updates[method])
        achieved = flops / seconds / 1e9
        print(f"{method} update: {flops / 1e9:.1f} GFLOP analytic ({counted / 1e9:.1f} counted by torch) in "
              f"{seconds:.2f} s = {achieved:.1f} GFLOP/s = {achieved / peak_gflops:.2f} of the matmul "
              f"(goal >= 0.5); the matmul floor of this update is {flops / 1e9 / peak_gflops:.2f} s")
    # What the goals ask of the work itself: both updates are matmul-bound, so their FLOP
    # ratios bound the speed ratios at equal efficiency.
    rollout_s, update_s = statistics.median(rollouts["ppo"]), statistics.median(updates["ppo"])
    vbrs_work = update_flops("vbrs", vbrs.learner, hp) / update_flops("ppo", ppo.learner, hp)
    sb3_work = update_flops("ppo", ppo.learner, hp) / sb3_update_flops(ppo.learner, hp)
    print(f"work: ours ppo rollout {rollout_s:.2f} s + update {update_s:.2f} s per iteration; update FLOPs "
          f"vbrs / ppo = {vbrs_work:.2f}, ours ppo / sb3 ppo = {sb3_work:.2f}")
    print(f"  vbrs / ppo cost if vbrs's update ran at ppo's FLOP/s: "
          f"{(rollout_s + vbrs_work * update_s) / (rollout_s + update_s):.2f}x")
    project(args.projection_episodes)


if __name__ == "__main__":
    main()
