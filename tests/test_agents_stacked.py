"""agents/stacked.py and agents/optim.py: R runs of one network and its optimiser as one computation
(the cohort's foundation).

(a) run r starts exactly where a single run of its seed starts; (b) the fp32 stack computes what R
separate modules do (to the tolerance measured below); (c) run r's numbers are bitwise the same
in a stack of 1 and a stack of 3, fp32 and both bf16 paths; (d) clipping and masking stay within a
run; (e) bf16 is close to fp32, its two paths are each within one bf16 rounding of the exact sum
per layer, forward and backward, and the path follows the CPU and its ISA limits. The networks
are those of docs/model.md §2 (5 x 128 ReLU), minibatch 1024.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from agents import stacked
from agents.config import TrainConfig
from agents.gae import td_target
from agents.methods import make_learner
from agents.networks import Actor, Critic, mlp
from agents.optim import StackedAdam, clip_grad_norm_
from agents.runaxis import RunAxis
from agents.stacked import ALIGN, StackedActor, StackedCritic, StackedMLP
from agents.vbrs import VBRSConfig
from duel2d.physics import DuelConfig

OBS, ACT, B = 28, 2, 1024
GAMMA, CLIP, ENT, MAX_NORM = 0.99, 0.2, 0.005, 0.5

# (b): largest deviation of the fp32 stack from separate nn modules, relative to the tensor's
# largest magnitude, measured at most 1.5e-6 (the critic's 1-wide output layer, padded to 16
# here, is a gemv in nn.Linear and rounds differently, and the padded output layers' gradients
# are summed in another order). The actor's forward is bitwise equal where this machine's
# sgemm gives its 4-wide output layer the bits of the padded one (narrow_as_padded).
RTOL_FP32 = 1e-5
# Adam's first step moves an element by lr g / (|g| + eps): a gradient error dg moves it by up to
# lr dg / eps, so the 1e-9-sized absolute errors of near-zero gradient elements show as
# ~1e-4 lr (measured at most 2e-4 lr over four seed sets). Later steps compound such
# differences as training does any perturbation: trajectories of the stack and of separate
# modules drift apart, which is why (c) asks bitwise identity across cohort sizes instead.
STEP_TOL = 2e-3  # in units of the learning rate
# (e): bf16 keeps 8 significant bits, unit roundoff u = 2^-8. Each of the 6 layers rounds its
# input, its weights and its output once: a relative error of at most about 3 u per layer, at
# most 18 u = 3.5% through the network to first order (ReLU and the orthogonal, norm-preserving
# initial weights do not amplify it). Measured: 0.5-0.7% (norm of the error over the norm of
# the fp32 output, critic and actor mean, three seed sets).
RTOL_BF16 = 18 * 2.0 ** -8


# The precisions a stack runs in: fp32, and bf16 on each of its paths (agents/stacked.py).
PATHS = [("fp32", None), ("bf16", "native"), ("bf16", "fp32")]


# Runs train single-threaded (TrainConfig.torch_threads = 1); run independence is a claim about that.
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@functools.cache
def narrow_as_padded() -> bool:
    """Whether this machine's sgemm computes an unpadded 4-wide layer (nn.Linear, the actor's output
    in agents.networks) bitwise as the stack's baddbmm of it padded to 16 columns: it does on Intel
    AVX-512 (Sapphire Rapids, where these tests were written), not on an AMD EPYC with AVX2 (1e-6
    relative). Its BLAS's property, not this code's; elsewhere the tests ask RTOL_FP32."""
    g = torch.Generator().manual_seed(0)
    x, w, b = torch.randn(64, 128, generator=g), torch.randn(4, 128, generator=g), torch.randn(4, generator=g)
    padded_w, padded_b = torch.cat([w, torch.zeros(12, 128)]), torch.cat([b, torch.zeros(12)])
    stack = torch.baddbmm(padded_b.expand(2, 1, 16), x.expand(2, 64, 128), padded_w.expand(2, 16, 128).transpose(1, 2))
    return torch.equal(torch.nn.functional.linear(x, w, b), stack[1, :, :4])


def as_single_run(got: torch.Tensor, expected: torch.Tensor) -> bool:
    """A stack's actor output against a single-run Actor's: bitwise where narrow_as_padded, else within RTOL_FP32."""
    return torch.equal(got, expected) if narrow_as_padded() else close(got, expected)


def minibatch(seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.randn(B, OBS, generator=g), "next_obs": torch.randn(B, OBS, generator=g),
            "rewards": torch.randn(B, generator=g), "terminated": (torch.rand(B, generator=g) < 0.05).float(),
            "actions": torch.randn(B, ACT, generator=g), "logprobs": torch.randn(B, generator=g) - 2.0,
            "advantages": torch.randn(B, generator=g)}


def stack_data(seeds) -> dict[str, torch.Tensor]:
    data = [minibatch(s) for s in seeds]
    return {k: torch.stack([d[k] for d in data]) for k in data[0]}


def critic_loss(critic, d):
    with torch.no_grad():
        target = td_target(d["rewards"], critic(d["next_obs"]), d["terminated"], GAMMA)
    return (critic(d["obs"]) - target).square().mean(-1)


def actor_loss(actor, d):
    newlogp, entropy = actor.log_prob_entropy(d["obs"], d["actions"])
    ratio = (newlogp - d["logprobs"]).exp()
    adv = d["advantages"]
    adv = (adv - adv.mean(-1, keepdim=True)) / (adv.std(-1, keepdim=True) + 1e-8)
    return torch.max(-adv * ratio, -adv * ratio.clamp(1 - CLIP, 1 + CLIP)).mean(-1) - ENT * entropy.mean(-1)


def stacked_pair(seeds, precision="fp32"):
    nets = stacked.seeded(seeds, lambda: (Actor(OBS, ACT), Critic(OBS)))
    return (StackedActor.from_actors([n[0] for n in nets], precision),
            StackedCritic.from_critics([n[1] for n in nets], precision))


def train(seeds, precision, steps=2, scale=None, stopped=()):
    """Steps of the stacked actor and critic on their runs' minibatches; every intermediate, per run.
    Runs ``stopped`` are stopped on the run axis from the start."""
    actor, critic = stacked_pair(seeds, precision)
    axis = RunAxis(seeds)
    for r in stopped:
        axis.stop(r)
    d = stack_data(seeds)
    trace = []
    for module, loss_fn, lr in ((critic, critic_loss, 1e-3), (actor, actor_loss, 3e-4)):
        opt = StackedAdam(module, lr, MAX_NORM, axis)
        grads: list[torch.Tensor] = []  # each parameter's gradient before the clip
        hooks = [p.register_post_accumulate_grad_hook(lambda p, into=grads: into.append(p.grad.clone()))
                 for p in module.parameters()]
        for _ in range(steps):
            loss = loss_fn(module, d)
            if scale is not None:
                loss = loss * scale
            grads.clear()
            norms = opt.step(loss)
            clipped = [p.grad.clone() for p in module.parameters()]
            trace.append({"loss": loss.detach(), "norms": norms, "grads": list(grads), "clipped": clipped,
                          "params": [p.detach().clone() for p in module.parameters()],
                          "moments": [opt.adam.state[p][k].clone() for p in module.parameters()
                                      for k in ("exp_avg", "exp_avg_sq")]})
        for hook in hooks:
            hook.remove()
        with torch.no_grad():
            trace.append({"out": list(module(d["obs"])) if module is actor else [module(d["obs"])]})
    return trace


def run_slices(trace, r):
    """Every tensor of a trace, row r (run r)."""
    return [t[r] for entry in trace for v in entry.values() for t in (v if isinstance(v, list) else [v])]


# --- (a) initialisation and export ---------------------------------------------------------

def test_init_is_mlp_under_each_seed_and_draws_nothing_globally():
    seeds = [3, 7, 11]
    torch.manual_seed(123)
    before = torch.get_rng_state()
    net = StackedMLP.from_seeds(seeds, OBS, 2 * ACT, out_gain=0.01)
    assert torch.equal(torch.get_rng_state(), before)
    for r, seed in enumerate(seeds):
        torch.manual_seed(seed)
        expected = mlp(OBS, 2 * ACT, out_gain=0.01).state_dict()
        got = net.run_state_dict(r)
        assert got.keys() == expected.keys()
        assert all(torch.equal(got[k], expected[k]) for k in expected)
    for w, b in zip(net.weights, net.biases):  # padding: every run's block a multiple of 16 floats
        assert w[0].numel() % ALIGN == 0 and b[0].numel() % ALIGN == 0
    assert not net.weights[-1][:, 2 * ACT:].any() and not net.biases[-1][..., 2 * ACT:].any()


def test_seeded_networks_are_those_of_a_single_run():
    """A run seeded s always built, under torch.manual_seed(s), VBRS's actor, V_x, V_m in that order;
    a cohort's learner starts each run there."""
    seeds = [0, 5]
    learner = make_learner("vbrs", TrainConfig(), VBRSConfig(), RunAxis(seeds), DuelConfig())
    for r, seed in enumerate(seeds):
        torch.manual_seed(seed)
        single = (Actor(OBS, ACT), Critic(OBS), Critic(OBS))
        for ours, theirs in zip((learner.actor.export(r), learner.critic.export(r), learner.main.export(r)), single):
            assert all(torch.equal(a, b) for a, b in zip(ours.state_dict().values(), theirs.state_dict().values()))


def test_exported_run_is_an_actor_and_an_opponent_file(tmp_path):
    from league.policy import load_policy, save_policy

    actor, critic = stacked_pair([4, 9])
    obs = torch.randn(2, 64, OBS)
    mean, log_std = actor(obs)
    exported = actor.export(1)
    assert isinstance(exported, Actor) and isinstance(critic.export(1), Critic)
    with torch.no_grad():
        assert as_single_run(exported(obs[1])[0], mean[1]) and as_single_run(exported(obs[1])[1], log_std[1])
        assert close(critic(obs)[1], critic.export(1)(obs[1]))
    path = save_policy(tmp_path / "opponent.pt", exported, DuelConfig(), kind="opponent", stage=1, iteration=0,
                       episodes=0)
    policy = load_policy(path, env_config=DuelConfig(), deterministic=True)
    assert torch.equal(torch.as_tensor(policy(obs[1].numpy())), exported(obs[1])[0])
    back = StackedMLP(2, OBS, 2 * ACT)
    back.load_run(1, exported.net.state_dict())
    assert all(torch.equal(a, b) for a, b in zip(back.run_state_dict(1).values(), actor.net.run_state_dict(1).values()))


def test_sample_draws_each_runs_noise_from_its_own_generator():
    actor, _ = stacked_pair([4, 9])
    obs = torch.randn(2, 64, OBS)
    gens = [torch.Generator().manual_seed(s) for s in (10, 20)]
    with torch.no_grad():
        action, logprob = actor.sample(obs, gens)
        for r, seed in enumerate((10, 20)):
            solo_action, solo_logprob = actor.export(r).sample(obs[r], torch.Generator().manual_seed(seed))
            assert as_single_run(action[r], solo_action) and as_single_run(logprob[r], solo_logprob)
    assert not torch.equal(gens[1].get_state(), torch.Generator().manual_seed(20).get_state())  # it drew


# --- (b) against separate modules ------------------------------------------------------------

def test_fp32_stack_trains_as_separate_modules():
    """Forward, gradients and one clipped Adam step (fused, eps 1e-5) per run, against plain modules."""
    seeds = [1, 2, 3]
    nets = stacked.seeded(seeds, lambda: (Actor(OBS, ACT), Critic(OBS)))
    actor, critic = stacked_pair(seeds)
    d = stack_data(seeds)
    with torch.no_grad():
        for r, (solo_actor, solo_critic) in enumerate(nets):
            assert as_single_run(actor(d["obs"])[0][r], solo_actor(d["obs"][r])[0])
            assert close(critic(d["obs"])[r], solo_critic(d["obs"][r]))
    for module, solos, loss_fn, lr in ((critic, [n[1] for n in nets], critic_loss, 1e-3),
                                       (actor, [n[0] for n in nets], actor_loss, 3e-4)):
        opt = StackedAdam(module, lr, MAX_NORM, RunAxis(seeds))
        loss = loss_fn(module, d)
        opt.step(loss)  # its gradients stay as clipped
        for r, solo in enumerate(solos):
            solo_opt = torch.optim.Adam(solo.parameters(), lr=lr, eps=1e-5, fused=True)  # a run's own Adam
            solo_loss = loss_fn(solo, {k: v[r] for k, v in d.items()})
            assert close(loss[r], solo_loss)
            solo_loss.backward()
            torch.nn.utils.clip_grad_norm_(solo.parameters(), MAX_NORM)
            assert_close(module, r, [p.grad for p in solo.parameters()], grads=True)
            solo_opt.step()
            assert_close(module, r, list(solo.parameters()), atol=STEP_TOL * lr)


def close(got: torch.Tensor, expected: torch.Tensor, rtol: float = RTOL_FP32, atol: float | None = None) -> bool:
    """Within ``atol``, by default ``rtol`` of the expected tensor's scale (its largest magnitude)."""
    atol = rtol * expected.abs().max() if atol is None else atol
    return bool((got - expected).abs().max() <= atol)


def assert_close(module, r, expected, grads=False, atol=None):
    """Run r of a stack against a plain module's tensors (weight, bias per layer)."""
    net = module.net
    got = [p.grad if grads else p for pair in zip(net.weights, net.biases) for p in pair]
    for g, e in zip(got, expected):
        g = g[r, :e.shape[0], :e.shape[1]] if e.dim() == 2 else g[r, 0, :e.shape[0]]
        assert close(g.detach(), e.detach(), atol=atol)


# --- (c) bitwise the same in a stack of 1 and of 3 --------------------------------------------

@pytest.mark.parametrize(("precision", "path"), PATHS)
def test_run_is_bitwise_the_same_alone_and_in_a_cohort(monkeypatch, precision, path):
    if path is not None:
        monkeypatch.setenv(stacked.BF16_PATH_ENV, path)
    alone = train([7], precision)
    cohort = train([3, 7, 11], precision)   # run 7 in the middle, other runs on other data
    last = train([11, 3, 7], precision)     # and last (it owns the end of every tensor)
    for other, r in ((cohort, 1), (last, 2)):
        pairs = list(zip(run_slices(alone, 0), run_slices(other, r)))
        assert len(pairs) > 100
        assert all(torch.equal(a, b) for a, b in pairs)


def test_relu16_is_relu():
    h = torch.randn(3, 64, 128).bfloat16().requires_grad_()
    g = torch.randn(3, 64, 128).bfloat16()
    out = stacked._relu16(h * 1)
    out.backward(g)
    expected = h.detach().relu()
    assert torch.equal(out, expected)
    assert torch.equal(h.grad, torch.ops.aten.threshold_backward(g, expected, 0))


# --- (d) clipping and masking stay within a run ---------------------------------------------

def test_a_huge_gradient_in_run_0_leaves_run_1_alone():
    calm = train([1, 2], "fp32")
    wild = train([1, 2], "fp32", scale=torch.tensor([1e6, 1.0]))
    assert all(torch.equal(a, b) for a, b in zip(run_slices(calm, 1), run_slices(wild, 1)))
    assert not all(torch.equal(a, b) for a, b in zip(run_slices(calm, 0), run_slices(wild, 0)))
    # run 0 was clipped to MAX_NORM, as torch's clip_grad_norm_ would have
    norm = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g[0]) for g in wild[0]["clipped"]]))
    assert wild[0]["norms"][0] > 1e3 and torch.isclose(norm, torch.tensor(MAX_NORM), rtol=1e-5)


def test_clip_grad_norm_per_run_is_torchs_on_each_run():
    net = StackedMLP.from_seeds([1, 2], OBS, 1)
    net(torch.randn(2, B, OBS)).square().mul(torch.tensor([100.0, 0.01]).view(2, 1, 1)).sum().backward()
    per_run = [[p.grad[r].clone() for p in net.parameters()] for r in range(2)]
    norms = clip_grad_norm_(list(net.parameters()), MAX_NORM)
    for r, grads in enumerate(per_run):
        params = [torch.nn.Parameter(torch.zeros_like(g)) for g in grads]
        for p, g in zip(params, grads):
            p.grad = g.clone()
        expected = torch.nn.utils.clip_grad_norm_(params, MAX_NORM)
        assert torch.isclose(norms[r], expected, rtol=1e-6)
        scale = min(1.0, MAX_NORM / (expected.item() + 1e-6))
        assert all(torch.allclose(p.grad[r], g * scale, rtol=1e-6, atol=0) for p, g in zip(net.parameters(), grads))


def test_a_masked_run_stays_put_and_the_others_step_as_unmasked():
    free = train([1, 2, 3], "fp32")
    masked = train([1, 2, 3], "fp32", stopped=[1])
    for r in (0, 2):
        assert all(torch.equal(a, b) for a, b in zip(run_slices(free, r), run_slices(masked, r)))
    actor, critic = stacked_pair([1, 2, 3])
    start = [p[1] for p in list(critic.parameters()) + list(actor.parameters())]
    end = [t[1] for entry in (masked[1], masked[4]) for t in entry["params"]]
    assert all(torch.equal(a, b) for a, b in zip(start, end))
    assert not any(m[1].any() for entry in (masked[1], masked[4]) for m in entry["moments"])


# --- (e) bf16 against fp32, and its two paths --------------------------------------------

@pytest.mark.parametrize("path", stacked.BF16_PATHS)
def test_bf16_forward_is_close_to_fp32(monkeypatch, path):
    monkeypatch.setenv(stacked.BF16_PATH_ENV, path)
    seeds = [1, 2, 3]
    obs = stack_data(seeds)["obs"]
    fp32, bf16 = stacked_pair(seeds, "fp32"), stacked_pair(seeds, "bf16")
    assert bf16[0].net.bf16_path == path and fp32[0].net.bf16_path is None
    for a, b in ((fp32[1](obs), bf16[1](obs)), (fp32[0](obs)[0], bf16[0](obs)[0])):
        assert b.dtype == torch.float32
        rel = torch.linalg.vector_norm(a - b) / torch.linalg.vector_norm(a)
        assert rel < RTOL_BF16, rel
    assert all(p.dtype == torch.float32 for p in bf16[0].parameters())


U_BF16, U_FP32 = 2.0 ** -8, 2.0 ** -24  # unit roundoffs: 8 and 24 significant bits, round to nearest


def rounding_bound(exact: torch.Tensor, magnitude: torch.Tensor, terms: int) -> torch.Tensor:
    """The largest error of one bf16 result of a sum of ``terms`` exact products: the sum's error in
    fp32, in any order of accumulation, is at most gamma_K |a_1|+...+|a_K| with gamma_K = K u / (1 - K u)
    (Higham, Accuracy and Stability, (3.5)); the result's rounding to bf16 adds u16 of the fp32 sum's
    magnitude. A product of two bf16 numbers (8 x 8 significant bits) is exact in fp32 (24), and in
    float64, where ``exact`` and ``magnitude`` are summed (its own error, ~2^-53 K, is below the bound's
    slack)."""
    gamma = terms * U_FP32 / (1 - terms * U_FP32)
    return U_BF16 * (exact.abs() + gamma * magnitude) + gamma * magnitude


def bf16_values(*shape: int, generator: torch.Generator) -> torch.Tensor:
    """Normal numbers that bf16 holds exactly, as fp32: operands that the paths' own roundings keep."""
    return torch.randn(*shape, generator=generator).bfloat16().float()


def one_layer(path: str, h: torch.Tensor, w: torch.Tensor, b: torch.Tensor, grad_out: torch.Tensor):
    """One layer on a bf16 path, as the stack's forward runs it, and its backward from ``grad_out``:
    (y, grad_h, grad_w, grad_b), fp32."""
    h, w, b = (t.clone().requires_grad_() for t in (h, w, b))
    if path == "native":
        h16 = h.detach().bfloat16().requires_grad_()
        y = stacked.linear_native_bf16(h16, w, b).float()
        y.backward(grad_out)
        return y.detach(), h16.grad.float(), w.grad, b.grad
    y = stacked.linear_fp32_route(stacked._round_bf16(h), w, b)
    y.backward(grad_out)
    return y.detach(), h.grad, w.grad, b.grad


def layer_operands(seed: int, runs: int = 3, batch: int = 256, width_in: int = 128, width_out: int = 144):
    """h (R, B, in), w (R, out, in), b (R, 1, out) and an output gradient g (R, B, out), of bf16 values."""
    gen = torch.Generator().manual_seed(seed)
    return (bf16_values(runs, batch, width_in, generator=gen),
            bf16_values(runs, width_out, width_in, generator=gen) * 2.0 ** -4,  # ~ 1/sqrt(in), and still exact
            bf16_values(runs, 1, width_out, generator=gen), bf16_values(runs, batch, width_out, generator=gen))


def exact_layer(h, w, b, g):
    """y = b + h w^T, grad_h = g w, grad_w = g^T h, grad_b = the sum of g over the batch, in float64: each
    as (value, the sum of its terms' magnitudes, its number of terms)."""
    h, w, b, g = (t.double() for t in (h, w, b, g))
    return {"y": (b + h @ w.transpose(1, 2), b.abs() + h.abs() @ w.abs().transpose(1, 2), h.shape[-1] + 1),
            "grad_h": (g @ w, g.abs() @ w.abs(), g.shape[-1]),
            "grad_w": (g.transpose(1, 2) @ h, g.abs().transpose(1, 2) @ h.abs(), g.shape[1]),
            "grad_b": (g.sum(1, keepdim=True), g.abs().sum(1, keepdim=True), g.shape[1])}


def worst_error(got: torch.Tensor, exact: tuple[torch.Tensor, torch.Tensor, int]) -> float:
    """The largest error of ``got`` in units of its element's ``rounding_bound`` (<= 1: within it)."""
    value, magnitude, terms = exact
    return ((got.double() - value).abs() / rounding_bound(value, magnitude, terms)).max().item()


@pytest.mark.parametrize("path", stacked.BF16_PATHS)
def test_each_bf16_path_is_one_rounding_of_the_exact_sum_per_layer(path):
    """Per element, forward and backward: a bf16 value, within ``rounding_bound`` of the exact result
    (measured here: 0.92-0.99 of it on both paths). The two paths then agree within the sum of
    their bounds: what "the same computation up to the order of accumulation" allows."""
    h, w, b, g = layer_operands(seed=11)
    got = dict(zip(("y", "grad_h", "grad_w", "grad_b"), one_layer(path, h, w, b, g)))
    for name, exact in exact_layer(h, w, b, g).items():
        assert got[name].dtype == torch.float32 and got[name].shape == exact[0].shape, name
        assert torch.equal(got[name], got[name].bfloat16().float()), f"{name} is not rounded to bf16"
        assert worst_error(got[name], exact) <= 1, name


def test_the_bound_tells_one_rounding_from_two_and_the_paths_differ_rarely():
    """The test above has teeth: a layer that rounds twice (the product to bf16, then the sum with
    the bias) breaks the bound, as an unrounded fp32 result breaks the bf16 check. And the paths,
    one computation up to the order of accumulation, differ in few elements (measured: 2e-5 of y,
    1e-5 of grad_h, 2e-4 of grad_w)."""
    h, w, b, g = layer_operands(seed=5)
    exact = exact_layer(h, w, b, g)["y"]
    twice = (torch.bmm(h.bfloat16(), w.bfloat16().transpose(1, 2)).float() + b).bfloat16().float()
    assert worst_error(twice, exact) > 1
    unrounded = torch.baddbmm(b, h, w.transpose(1, 2))
    assert not torch.equal(unrounded, unrounded.bfloat16().float())
    native, route = one_layer("native", h, w, b, g), one_layer("fp32", h, w, b, g)
    for a, c in zip(native, route):
        assert (a != c).double().mean() < 1e-3


def test_bf16_path_follows_the_cpu_its_isa_limits_and_the_override(monkeypatch):
    for name in (stacked.BF16_PATH_ENV, "ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA"):
        monkeypatch.delenv(name, raising=False)

    def cpu(bf16: bool, amx: bool, capability: str) -> None:
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: bf16)
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
        monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: capability)

    cpu(bf16=True, amx=False, capability="AVX512")    # Zen 4/5
    assert stacked.bf16_path() == "native"
    cpu(bf16=False, amx=True, capability="AVX512")    # Sapphire Rapids
    assert stacked.bf16_path() == "native"
    assert StackedMLP(1, 3, 2, 8, 1, precision="bf16").bf16_path == "native"
    cpu(bf16=False, amx=False, capability="AVX2")     # Zen 3
    assert stacked.bf16_path() == "fp32"
    cpu(bf16=True, amx=False, capability="AVX2")      # ATEN_CPU_CAPABILITY=avx2 on a bf16 CPU
    assert stacked.bf16_path() == "fp32"
    cpu(bf16=True, amx=True, capability="AVX512")
    for limit in ("AVX2", "avx512_core_vnni", "AVX512_CORE"):
        monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", limit)
        assert stacked.bf16_path() == "fp32", limit
    for limit in ("AVX512_CORE_BF16", "AVX512_CORE_AMX", "ALL"):
        monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", limit)
        assert stacked.bf16_path() == "native", limit
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA")
    monkeypatch.setenv("DNNL_MAX_CPU_ISA", "AVX2")
    assert stacked.bf16_path() == "fp32"
    monkeypatch.setenv(stacked.BF16_PATH_ENV, "native")
    assert stacked.bf16_path() == "native"
    cpu(bf16=True, amx=True, capability="AVX512")
    monkeypatch.delenv("DNNL_MAX_CPU_ISA")
    monkeypatch.setenv(stacked.BF16_PATH_ENV, "fp32")
    assert stacked.bf16_path() == "fp32"
    assert StackedMLP(1, 3, 2, 8, 1, precision="fp32").bf16_path is None
    monkeypatch.setenv(stacked.BF16_PATH_ENV, "bf16")
    with pytest.raises(ValueError, match="DUEL2D_BF16_PATH"):
        StackedMLP(1, 3, 2, 8, 1, precision="bf16")


def test_the_avx2_limit_reaches_torch_and_the_path():
    """Set before torch starts, as a user would, the limits make torch dispatch AVX2 kernels and the
    stack take the fp32 path, on any CPU: how a bf16 machine reproduces an AVX2 one."""
    env = {**os.environ, "ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2"}
    env.pop(stacked.BF16_PATH_ENV, None)
    code = ("import torch; from agents.stacked import bf16_path; "
            "print(torch.backends.cpu.get_cpu_capability(), bf16_path())")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=Path(__file__).parents[1])
    assert out.stdout.split() == ["AVX2", "fp32"]


def test_native_bf16_hardware_is_what_the_cpu_flags_say():
    cpuinfo = Path("/proc/cpuinfo")
    if not cpuinfo.exists():
        pytest.skip("no /proc/cpuinfo to read the CPU's flags from")
    flags = set(cpuinfo.read_text().split())
    hardware = torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
    assert hardware == bool(flags & {"avx512_bf16", "amx_tile"})
