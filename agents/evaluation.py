"""Evaluation of a run's policy (docs/model.md §4): the points of eval.csv, each exactly as alone.

Evaluation ``index`` j (the one at training episode j * ``eval_every``) plays one episode in
each of ``eval_episodes`` arenas of a DuelVectorEnv of its own, arena i seeded ``eval_seed +
eval_episodes * j + i`` (the same for every method and seed), against a fresh opponent whose
sampling seed is fixed per j; the ego samples its actions as in training, with a seed fixed
per j too, so that ``j_hat`` estimates J(pi) of the policy being trained
(``eval_deterministic = true`` plays its mean action instead, the greedy policy). Nothing of it
enters learning. A cohort plays all of an iteration's evaluations in one batch
(:func:`evaluate_together`), each scoring exactly what it scores alone.
"""

from __future__ import annotations

from collections.abc import Callable

from agents.config import TrainConfig
from agents.networks import Actor, ActorPolicy
from agents.rollout import Policy, PolicyBlocks
from agents.runaxis import derive_seed
from duel2d.match import MatchResult, play_episodes
from duel2d.physics import DuelConfig


def evaluate(actor: Actor, make_opponent: Callable[[int], Policy], index: int, hp: TrainConfig,
             duel_config: DuelConfig, seat: str = "a") -> dict[str, float]:
    """Evaluation ``index`` of ``actor``: see :func:`evaluate_together`."""
    return evaluate_together([(actor, index)], make_opponent, hp, duel_config, seat)[0]


def evaluate_together(requests: list[tuple[Actor, int]], make_opponent: Callable[[int], Policy],
                      hp: TrainConfig, duel_config: DuelConfig, seat: str = "a"
                      ) -> list[dict[str, float]]:
    """Evaluations ``(actor, index)``, played in one batch, each exactly as alone (the module docstring).

    One env holds every evaluation's arenas, and copies of one opponent network act in one
    forward (agents.rollout.PolicyBlocks). Rates and ``j_hat``, the mean discounted return
    sum_t gamma^t r_t under the preset reward, are the learner's, in its ``seat``; rewards are
    zero-sum (docs/model.md §1.5), so seat b's return is minus seat a's.
    """
    n = hp.eval_episodes
    egos = PolicyBlocks([ActorPolicy(actor, deterministic=hp.eval_deterministic,
                                     seed=derive_seed(hp.eval_seed, index, 2)) for actor, index in requests], n)
    opponents = PolicyBlocks([make_opponent(derive_seed(hp.eval_seed, index, 1)) for _, index in requests], n)
    seeds = [hp.eval_seed + n * index + i for _, index in requests for i in range(n)]
    seats = (egos, opponents) if seat == "a" else (opponents, egos)
    played = play_episodes(*seats, len(seeds), seed=seeds, config=duel_config, gamma=hp.gamma)
    rows = []
    for j in range(len(requests)):
        block = slice(j * n, (j + 1) * n)
        result = MatchResult(played.outcome[block], played.length[block], played.discounted_return[block])
        j_hat = float(result.discounted_return.mean())
        if seat == "a":
            wins, losses = result.win_rate, result.loss_rate
        else:
            wins, losses, j_hat = result.loss_rate, result.win_rate, -j_hat
        rows.append({"win_rate": wins, "loss_rate": losses, "draw_rate": result.draw_rate, "j_hat": j_hat})
    return rows
