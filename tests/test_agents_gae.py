"""GAE with the masked bootstrap of docs/model.md §2.4, against a 5-step trajectory computed by hand.

gamma = 0.9 and lambda = 0.8 (so gamma lambda = 0.72) keep the arithmetic short.
Rewards r = (1, 0, 2, 0, 3), V(s_t) = (0.5, 1.0, 1.5, 2.0, 2.5) and
V(s_{t+1}) = (1.0, 1.5, 2.0, 2.5, 4.0): the last entry is V of the final observation
(on truncation) or of the observation after the rollout (mid-rollout).
"""

from __future__ import annotations

import pytest
import torch

from agents.gae import explained_variance, gae, td_target

GAMMA, LAM = 0.9, 0.8
GL = GAMMA * LAM
REWARDS = [1.0, 0.0, 2.0, 0.0, 3.0]
VALUES = [0.5, 1.0, 1.5, 2.0, 2.5]
NEXT_VALUES = [1.0, 1.5, 2.0, 2.5, 4.0]


def column(values):
    return torch.tensor(values, dtype=torch.float64)[:, None]  # [T = 5, N = 1]


def run(terminated, truncated):
    term, trunc = column(terminated), column(truncated)
    dones = torch.maximum(term, trunc)
    return gae(column(REWARDS), column(VALUES), column(NEXT_VALUES), term, dones, GAMMA, LAM)[:, 0].tolist()


# TD errors of the four steps that bootstrap normally: r_t + 0.9 V(s_{t+1}) - V(s_t).
D0 = 1.0 + 0.9 * 1.0 - 0.5   # 1.4
D1 = 0.0 + 0.9 * 1.5 - 1.0   # 0.35
D2 = 2.0 + 0.9 * 2.0 - 1.5   # 2.3
D3 = 0.0 + 0.9 * 2.5 - 2.0   # 0.25


def test_termination_stops_the_bootstrap():
    # d_4 = 1: delta_4 = r_4 - V(s_4) = 3 - 2.5, and V(s_5) = 4.0 is ignored.
    a4 = 3.0 - 2.5
    a3 = D3 + GL * a4
    a2 = D2 + GL * a3
    a1 = D1 + GL * a2
    a0 = D0 + GL * a1
    assert run([0, 0, 0, 0, 1], [0, 0, 0, 0, 0]) == pytest.approx([a0, a1, a2, a3, a4], abs=1e-12)
    assert a0 == pytest.approx(3.07200128, abs=1e-12)


def test_truncation_bootstraps_from_the_final_observation():
    # Time limit at t = 4: delta_4 = 3 + 0.9 * 4.0 - 2.5, the sum still ends there.
    a4 = 3.0 + 0.9 * 4.0 - 2.5
    a3 = D3 + GL * a4
    a2 = D2 + GL * a3
    a1 = D1 + GL * a2
    a0 = D0 + GL * a1
    assert run([0, 0, 0, 0, 0], [0, 0, 0, 0, 1]) == pytest.approx([a0, a1, a2, a3, a4], abs=1e-12)
    assert a0 == pytest.approx(4.039460096, abs=1e-12)


def test_trajectory_ending_mid_rollout():
    # The episode terminates at t = 2; a new one runs at t = 3, 4 and is cut by the rollout's end.
    a4 = 3.0 + 0.9 * 4.0 - 2.5          # the rollout's last step bootstraps from V(s_5)
    a3 = D3 + GL * a4
    a2 = 2.0 - 1.5                      # d_2 = 1: no bootstrap and no carry from the next episode
    a1 = D1 + GL * a2
    a0 = D0 + GL * a1
    assert run([0, 0, 1, 0, 0], [0, 0, 0, 0, 0]) == pytest.approx([a0, a1, a2, a3, a4], abs=1e-12)
    # A truncation at t = 2 also cuts the sum, but bootstraps from V(final observation) = 2.0.
    a2_trunc = D2
    expected = [D0 + GL * (D1 + GL * a2_trunc), D1 + GL * a2_trunc, a2_trunc, a3, a4]
    assert run([0, 0, 0, 0, 0], [0, 0, 1, 0, 0]) == pytest.approx(expected, abs=1e-12)


def test_arenas_are_independent_columns():
    # The three cases side by side in one [5, 3] call give each column's own answer.
    term = torch.tensor([[0, 0, 0], [0, 0, 0], [0, 0, 1], [0, 0, 0], [1, 0, 0]], dtype=torch.float64)
    trunc = torch.tensor([[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 1, 0]], dtype=torch.float64)
    wide = lambda xs: column(xs).repeat(1, 3)  # noqa: E731
    adv = gae(wide(REWARDS), wide(VALUES), wide(NEXT_VALUES), term, torch.maximum(term, trunc), GAMMA, LAM)
    assert adv[:, 0].tolist() == pytest.approx(run([0, 0, 0, 0, 1], [0] * 5), abs=1e-12)
    assert adv[:, 1].tolist() == pytest.approx(run([0] * 5, [0, 0, 0, 0, 1]), abs=1e-12)
    assert adv[:, 2].tolist() == pytest.approx(run([0, 0, 1, 0, 0], [0] * 5), abs=1e-12)


def test_td_target_masks_only_termination():
    r, v_next = torch.tensor([1.0, 1.0, 1.0]), torch.tensor([2.0, 2.0, 2.0])
    assert td_target(r, v_next, torch.tensor([0.0, 1.0, 0.0]), 0.5).tolist() == [2.0, 1.0, 2.0]


def test_lambda_one_gives_discounted_returns_and_zero_gives_td_errors():
    term = column([0, 0, 0, 0, 1])
    mc = gae(column(REWARDS), column(VALUES), column(NEXT_VALUES), term, term, GAMMA, 1.0)[:, 0]
    returns = [1 + 0.9 * 0 + 0.81 * 2 + 0.729 * 0 + 0.6561 * 3, 0 + 0.9 * 2 + 0.81 * 0 + 0.729 * 3,
               2 + 0.9 * 0 + 0.81 * 3, 0 + 0.9 * 3, 3.0]
    assert (mc + column(VALUES)[:, 0]).tolist() == pytest.approx(returns, abs=1e-12)
    td = gae(column(REWARDS), column(VALUES), column(NEXT_VALUES), term, term, GAMMA, 0.0)[:, 0]
    assert td.tolist() == pytest.approx([D0, D1, D2, D3, 0.5], abs=1e-12)


def test_explained_variance_per_run():
    target = torch.tensor([[1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0, 4.0], [2.0, 2.0, 2.0, 2.0]])
    predicted = torch.stack([target[0], torch.full((4,), 2.5), target[2]])
    ev = explained_variance(predicted, target)
    assert ev[0] == 1.0 and ev[1] == pytest.approx(0.0) and torch.isnan(ev[2])  # a constant target: undefined
