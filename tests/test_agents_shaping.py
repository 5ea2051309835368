"""The methods' rewards and VBRS's coefficient against hand computation (docs/model.md §2.2-§2.5).

Constants written out here by hand from docs/model.md: VBRS rho = 0.05, L_0 = 1, beta_max = 0.01,
tau = 0.1, dbeta = 0.0005, beta_0 = 0; PBRS w_theta = w_d = 0.5, D = 20 sqrt 2;
BSRS eta_b = 0.5; RND c_int = 0.1.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch
from torch import nn

from agents.bsrs import BSRS, BSRSConfig, bsrs_reward
from agents.config import TrainConfig
from agents.critic import values
from agents.optim import StackedAdam
from agents.pbrs import PBRSConfig, attack_angle_and_distance, pbrs_reward, potential
from agents.rnd import RND, RNDConfig
from agents.rollout import Rollout
from agents.runaxis import RunAxis
from agents.vbrs import VBRS, BetaSchedule, VBRSConfig, VBRSFixed, beta_step, shaped_reward
from duel2d.physics import DuelConfig

RHO, L0, BETA_MAX, TAU, DBETA = 0.05, 1.0, 0.01, 0.1, 0.0005
GAMMA = 0.99
DIAGONAL = 20.0 * math.sqrt(2.0)
T, N = 5, 2


def small_hp(**overrides) -> TrainConfig:
    values = dict(num_envs=N, num_steps=T, minibatch=5, epochs=2, hidden_units=16, hidden_layers=2)
    values.update(overrides)
    return TrainConfig(**values)


def make_batch(seed: int = 0, terminated=None, truncated=None) -> Rollout:
    """A hand-made [5, 2] rollout of a cohort of one (leading run axis of 1): random observations,
    arena 0 terminates at t = 2, arena 1 truncates at 4."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand((T, N, 28), generator=g) * 2 - 1
    next_obs = torch.rand((T, N, 28), generator=g) * 2 - 1
    term = torch.zeros(T, N) if terminated is None else terminated
    trunc = torch.zeros(T, N) if truncated is None else truncated
    if terminated is None:
        term[2, 0] = 1.0
    if truncated is None:
        trunc[4, 1] = 1.0
    return Rollout(obs=obs[None], actions=torch.randn((1, T, N, 2), generator=g),
                   logprobs=torch.full((1, T, N), -2.0), rewards=torch.randn((1, T, N), generator=g),
                   terminated=term[None], truncated=trunc[None], next_obs=next_obs[None],
                   episodes_per_step=np.zeros((1, T), dtype=np.int64), outcomes=[np.zeros(0)], lengths=[np.zeros(0)])


def learner_of(klass, hp, cfg, seed: int = 0):
    """A cohort of one run of ``klass``, its networks initialised from ``seed``."""
    return klass(hp, cfg, RunAxis([seed]), DuelConfig())


def start(beta0: float = 0.0) -> BetaSchedule:
    return BetaSchedule.start(1, beta0)


def step_one_run(state: BetaSchedule, loss: float, cfg: VBRSConfig, fixed: bool = False) -> BetaSchedule:
    """beta_step for a cohort of one, L_k = ``loss``."""
    return beta_step(state, torch.tensor([loss], dtype=torch.float64), cfg, fixed)


class Probe(nn.Module):
    """A critic of one run with a known value: V(s) = w (s_0 + 2 s_1) with one parameter w = 1."""

    def __init__(self):
        super().__init__()
        self.w = nn.Parameter(torch.ones(1))

    def forward(self, obs):
        return self.w.view(-1, *[1] * (obs.dim() - 2)) * (obs[..., 0] + 2.0 * obs[..., 1])


def probe_value(obs):
    return obs[..., 0] + 2.0 * obs[..., 1]


# --- VBRS --------------------------------------------------------------------------------

def test_beta_schedule_by_hand():
    cfg = VBRSConfig()
    losses = [2.0, 1.0, 0.5]
    # Lbar_1 = L_1 (Lbar_0 = L_1), then the EMA with rho = 0.05.
    lbar = [2.0, 0.95 * 2.0 + 0.05 * 1.0]
    lbar.append(0.95 * lbar[1] + 0.05 * 0.5)
    conf = [math.exp(-x / L0) for x in lbar]
    target = [BETA_MAX * c for c in conf]
    beta = [0.0]
    for k in range(3):
        step = TAU * (target[k] - beta[-1])  # all below dbeta = 0.0005 here, so no clipping
        assert abs(step) < DBETA
        beta.append(beta[-1] + step)
    state = start()
    for k, loss in enumerate(losses):
        state = step_one_run(state, loss, cfg)
        assert int(state.k[0]) == k + 1
        assert float(state.lbar[0]) == pytest.approx(lbar[k], rel=1e-12)
        assert float(state.confidence[0]) == pytest.approx(conf[k], rel=1e-12)
        assert float(state.target[0]) == pytest.approx(target[k], rel=1e-12)
        assert float(state.beta[0]) == pytest.approx(beta[k + 1], rel=1e-12)
    assert lbar[2] == pytest.approx(1.8775)
    assert beta[1] == pytest.approx(0.1 * 0.01 * math.exp(-2.0))


def test_beta_is_rate_limited_both_ways():
    cfg = VBRSConfig(beta_max=0.05)
    state = start()
    # A tiny loss: confidence ~1, target ~0.05; tau (0.05 - beta) > dbeta while beta < 0.045,
    # so beta climbs by exactly dbeta = 0.0005 per iteration.
    for k in range(1, 21):
        state = step_one_run(state, 1e-9, cfg)
        assert float(state.beta[0]) == pytest.approx(k * DBETA, rel=1e-9)
    assert float(state.beta[0]) == pytest.approx(0.01)
    # A huge loss: Lbar = 0.95 Lbar + 0.05 * 1e6 makes the confidence and the target 0;
    # tau (0 - beta) = -0.001 is clipped to -dbeta while beta > 0.005, then beta shrinks by 10%.
    for k in range(1, 11):
        state = step_one_run(state, 1e6, cfg)
        assert float(state.target[0]) == 0.0
        assert float(state.beta[0]) == pytest.approx(0.01 - k * DBETA, rel=1e-9)
    state = step_one_run(state, 1e6, cfg)
    assert float(state.beta[0]) == pytest.approx(0.005 - 0.1 * 0.005, rel=1e-9)


def test_beta_moves_a_tenth_of_the_way_below_the_limit():
    cfg = VBRSConfig(beta_max=0.002)
    state = step_one_run(start(), 0.0, cfg)  # c = 1, target 0.002, tau * 0.002 = 0.0002 < dbeta
    assert float(state.beta[0]) == pytest.approx(0.0002)
    state = step_one_run(state, 0.0, cfg)
    assert float(state.beta[0]) == pytest.approx(0.0002 + 0.1 * (0.002 - 0.0002))


def test_vbrs_fixed_keeps_beta_max():
    cfg = VBRSConfig()
    state = start()
    for loss in [5.0, 0.0, 100.0, 0.3]:
        state = step_one_run(state, loss, cfg, fixed=True)
        assert float(state.beta[0]) == BETA_MAX


def test_shaped_reward_formula():
    r = torch.tensor([1.0, -2.0, 0.5])
    v_next = torch.tensor([3.0, 4.0, -1.0])
    term = torch.tensor([0.0, 1.0, 0.0])
    assert shaped_reward(r, v_next, term, 0.01).tolist() == pytest.approx([1.0 + 0.03, -2.0, 0.5 - 0.01])


def vbrs_with_probes(fixed=False):
    hp = small_hp(critic_lr=0.0)  # the critics never move: their targets are then known exactly
    learner = learner_of(VBRSFixed if fixed else VBRS, hp, VBRSConfig())
    learner.main, learner.critic = Probe(), Probe()
    learner.critic.w.data.fill_(0.5)  # V_x = 0.5 (s_0 + 2 s_1), V_m = s_0 + 2 s_1
    learner.main_opt, learner.critic_opt = (StackedAdam(critic, 0.0, hp.max_grad_norm, learner.axis)
                                            for critic in (learner.main, learner.critic))
    return learner


def test_vbrs_update_targets_shaped_reward_and_advantages_by_hand():
    learner = vbrs_with_probes()
    batch = make_batch()
    r, term, dones = batch.rewards, batch.terminated, batch.dones
    vm, vm_next = probe_value(batch.obs), probe_value(batch.next_obs)
    vx, vx_next = 0.5 * vm, 0.5 * vm_next
    stats = learner.update(batch)

    # Main critic: masked TD target on r; L_1 after the (null) update.
    loss_1 = ((r + GAMMA * (1 - term) * vm_next - vm) ** 2).mean().item()
    assert float(stats["main_td_loss"][0]) == pytest.approx(loss_1, rel=1e-5)
    assert float(stats["main_critic_loss"][0]) == pytest.approx(loss_1, rel=1e-5)  # equal minibatches, unchanged critic
    beta_1 = 0.0 + min(TAU * BETA_MAX * math.exp(-loss_1 / L0), DBETA)
    assert float(learner.beta[0]) == pytest.approx(beta_1, rel=1e-9)
    assert float(stats["main_td_loss_ema"][0]) == pytest.approx(loss_1, rel=1e-5)

    # Shaped reward r~ = r + beta_1 V_m(s') (0 at terminal s').
    r_tilde = r + beta_1 * (1 - term) * vm_next
    assert torch.allclose(learner.last["reward"], r_tilde, atol=1e-6)

    # Auxiliary critic: masked TD target on r~.
    aux_loss = ((r_tilde + GAMMA * (1 - term) * vx_next - vx) ** 2).mean().item()
    assert float(stats["critic_loss"][0]) == pytest.approx(aux_loss, rel=1e-5)

    # Actor advantages: GAE over delta~ from V_x, cut at each trajectory's end.
    delta = r_tilde + GAMMA * (1 - term) * vx_next - vx
    adv = torch.zeros(T, N)
    for i in range(N):
        running = 0.0
        for t in reversed(range(T)):
            running = delta[0, t, i] + GAMMA * 0.95 * (1 - dones[0, t, i]) * running
            adv[t, i] = running
    assert torch.allclose(learner.last["advantages"][0], adv, atol=1e-5)

    # Iteration 2 continues the EMA and the rate-limited beta.
    batch2 = make_batch(seed=1)
    loss_2 = ((batch2.rewards + GAMMA * (1 - batch2.terminated) * probe_value(batch2.next_obs)
               - probe_value(batch2.obs)) ** 2).mean().item()
    learner.update(batch2)
    lbar_2 = 0.95 * loss_1 + 0.05 * loss_2
    beta_2 = beta_1 + max(min(TAU * (BETA_MAX * math.exp(-lbar_2) - beta_1), DBETA), -DBETA)
    assert float(learner.schedule.lbar[0]) == pytest.approx(lbar_2, rel=1e-5)
    assert float(learner.beta[0]) == pytest.approx(beta_2, rel=1e-6)


def test_vbrs_fixed_shapes_with_beta_max_from_the_start():
    learner = vbrs_with_probes(fixed=True)
    batch = make_batch()
    learner.update(batch)
    assert float(learner.beta[0]) == BETA_MAX
    expected = batch.rewards + BETA_MAX * (1 - batch.terminated) * probe_value(batch.next_obs)
    assert torch.allclose(learner.last["reward"], expected, atol=1e-6)


def test_vbrs_shapes_with_the_main_critic_after_its_update():
    learner = learner_of(VBRS, small_hp(), VBRSConfig(beta_max=0.05, dbeta=1.0, tau=1.0))
    before = copy.deepcopy(learner.main)
    batch = make_batch()
    learner.update(batch)
    after_next, before_next = values(learner.main, batch)[1], values(before, batch)[1]
    assert not torch.allclose(after_next, before_next)  # V_m did move
    beta = float(learner.beta[0])
    expected = batch.rewards + beta * (1 - batch.terminated) * after_next
    assert beta > 0
    assert torch.allclose(learner.last["reward"], expected, atol=1e-6)


# --- PBRS --------------------------------------------------------------------------------

def own_frame_obs(own_p, own_h, opp_p):
    obs = torch.zeros(28)
    obs[0:2] = torch.tensor(own_p) / 10.0
    obs[4:6] = torch.tensor(own_h)
    obs[6:8] = torch.tensor(opp_p) / 10.0
    return obs


def test_pbrs_potential_by_hand():
    cfg = PBRSConfig()
    obs = own_frame_obs((1.0, -2.0), (1.0, 0.0), (4.0, 2.0))  # opponent 3 east, 4 north: d = 5, cos = 0.6
    theta, d = attack_angle_and_distance(obs)
    assert theta.item() == pytest.approx(math.acos(0.6), abs=1e-6)
    assert d.item() == pytest.approx(5.0, abs=1e-5)
    phi = -(0.5 * math.acos(0.6) / math.pi + 0.5 * 5.0 / DIAGONAL)
    assert potential(obs, cfg, DIAGONAL).item() == pytest.approx(phi, abs=1e-6)
    behind = own_frame_obs((0.0, 0.0), (0.0, 1.0), (0.0, -2.0))  # straight behind: theta = pi
    assert potential(behind, cfg, DIAGONAL).item() == pytest.approx(-(0.5 + 0.5 * 2.0 / DIAGONAL), abs=1e-6)


def test_pbrs_reward_formula():
    cfg = PBRSConfig()
    s = own_frame_obs((0.0, 0.0), (1.0, 0.0), (3.0, 0.0))    # theta 0, d 3
    s1 = own_frame_obs((0.0, 0.0), (0.0, 1.0), (3.0, 0.0))   # theta pi/2, d 3
    phi_s, phi_s1 = -(0.5 * 3.0 / DIAGONAL), -(0.5 * 0.5 + 0.5 * 3.0 / DIAGONAL)
    obs, nxt = torch.stack([s, s]), torch.stack([s1, s1])
    out = pbrs_reward(torch.tensor([0.2, 0.2]), obs, nxt, torch.tensor([0.0, 1.0]), GAMMA, cfg, DIAGONAL)
    assert out.tolist() == pytest.approx([0.2 + GAMMA * phi_s1 - phi_s, 0.2 - phi_s], abs=1e-6)


def test_pbrs_terms_telescope_over_a_terminated_episode():
    g = torch.Generator().manual_seed(3)
    steps = 40
    states = torch.rand((steps + 1, 28), generator=g, dtype=torch.float64) * 2 - 1
    states[:, 4:6] = states[:, 4:6] / states[:, 4:6].norm(dim=-1, keepdim=True)  # unit headings
    terminated = torch.zeros(steps, dtype=torch.float64)
    terminated[-1] = 1.0
    zero = torch.zeros(steps, dtype=torch.float64)
    f = pbrs_reward(zero, states[:-1], states[1:], terminated, GAMMA, PBRSConfig(), DIAGONAL)
    discounted = (GAMMA ** torch.arange(steps, dtype=torch.float64) * f).sum()
    assert discounted.item() == pytest.approx(-potential(states[0], PBRSConfig(), DIAGONAL).item(), abs=1e-10)


# --- BSRS --------------------------------------------------------------------------------

def test_bsrs_reward_formula():
    r = torch.tensor([1.0, 1.0])
    v, v_next = torch.tensor([2.0, 2.0]), torch.tensor([4.0, 4.0])
    out = bsrs_reward(r, v, v_next, torch.tensor([0.0, 1.0]), GAMMA, 0.5)
    assert out.tolist() == pytest.approx([1.0 + 0.5 * (GAMMA * 4.0 - 2.0), 1.0 + 0.5 * (0.0 - 2.0)])


def test_bsrs_uses_its_critic_before_the_update():
    learner = learner_of(BSRS, small_hp(), BSRSConfig(), seed=1)
    before = copy.deepcopy(learner.critic)
    batch = make_batch()
    learner.update(batch)
    v, v_next = values(before, batch)
    assert not torch.allclose(values(learner.critic, batch)[0], v)  # the critic did move
    expected = batch.rewards + 0.5 * (GAMMA * (1 - batch.terminated) * v_next - v)
    assert torch.allclose(learner.last["reward"], expected, atol=1e-6)


# --- RND ---------------------------------------------------------------------------------

def test_rnd_novelty_falls_on_familiar_states_and_stays_high_on_new_ones():
    hp = TrainConfig(num_envs=16, num_steps=64, minibatch=256, epochs=1)
    learner = learner_of(RND, hp, RNDConfig())
    g = torch.Generator().manual_seed(1)
    familiar = torch.rand((1, 1024, 28), generator=g) * 0.5          # one corner of observation space
    learner.obs_rms = learner.obs_rms.updated(familiar)
    x_familiar = learner.normalise(familiar)
    with torch.no_grad():
        start = learner.prediction_error(x_familiar).mean().item()
    for _ in range(60):
        learner.fit_predictor(x_familiar)
    new = -torch.rand((1, 1024, 28), generator=g) * 0.5                # states never seen
    with torch.no_grad():
        end = learner.prediction_error(x_familiar).mean().item()
        novel = learner.prediction_error(learner.normalise(new)).mean().item()
    assert end < 0.1 * start
    assert novel > 10 * end


def test_rnd_reward_is_r_plus_scaled_intrinsic():
    hp = small_hp(critic_lr=0.0)
    learner = learner_of(RND, hp, RNDConfig())
    batch = make_batch()
    learner.update(batch)
    # Recompute by hand with the statistics the update left (obs stats from s', one batch).
    x = ((batch.next_obs - batch.next_obs.reshape(-1, 28).double().mean(0))
         / torch.sqrt(batch.next_obs.reshape(-1, 28).double().var(0, unbiased=False) * (10 / (10 + 1e-4))
                      + 1e-8)).clamp(-5, 5).float()
    with torch.no_grad():
        flat = batch.flat(x)
        e = batch.unflat((learner.target(flat) - learner.predictor(flat)).square().sum(-1))
    returns = torch.zeros(T, N, dtype=torch.float64)
    running = torch.zeros(N, dtype=torch.float64)
    for t in range(T):
        running = 0.99 * running + e[0, t]
        returns[t] = running
    std = torch.sqrt(learner.int_returns.rms.var)
    assert learner.int_returns.rms.mean.item() == pytest.approx(returns.mean().item() * 10 / (10 + 1e-4), rel=1e-4)
    expected = batch.rewards + 0.1 * (e / std).float()
    assert torch.allclose(learner.last["reward"], expected, rtol=1e-3, atol=1e-4)
