"""Stacked networks for cohort training: R independent runs of one network as one computation.

A :class:`StackedMLP` holds R copies of ``agents.networks.mlp`` with every parameter stacked
along a leading run axis: layer weights (R, out, in) (nn.Linear's layout, one matrix per run)
and biases (R, 1, out). Its forward takes x (R, B, in) and computes each layer as one batched
matmul with the bias fused in (``torch.baddbmm``), ReLU in place. :class:`StackedActor` and
:class:`StackedCritic` wrap it as agents.networks' ``Actor`` and ``Critic`` do; each stack
exports run r as its single-run network (``export(r)``, e.g. for an opponent file) and loads
run r from one (``load_run(r, state_dict)``). Their optimiser, with the per-run gradient clip,
is agents/optim.py's ``StackedAdam``.

``precision="bf16"`` runs the matmuls in bfloat16: bf16 operands (weights, biases and input
rounded per forward), fp32 accumulation, a bf16 result, in the backward pass as well. Master
weights, gradients, Adam state and losses stay fp32: the casts ``torch.autocast("cpu",
torch.bfloat16)`` would insert around baddbmm, made explicit so that the precision is the
stack's, not the caller's context. It takes one of two paths (:func:`bf16_path`), chosen when a
stack is built and kept in ``StackedMLP.bf16_path``:

- ``"native"``, where the CPU multiplies bf16 in hardware (AVX512-BF16 or AMX) and torch may use
  it: torch's bf16 baddbmm, activations bf16 between layers (ReLU on their int16 view,
  :class:`_ReLU16`), the output cast back to fp32.
- ``"fp32"``, elsewhere: torch's bf16 GEMM is a slow fallback there (7-11x fp32's time). Each
  matmul runs as an fp32 baddbmm of operands rounded to bf16 and its result is rounded to bf16
  (:class:`_RoundBF16`, which rounds the gradient on the way back, as the casts of the native
  path do), so activations are bf16 values held in fp32. The same computation up to the order
  of accumulation, which differs between bf16 kernels anyway: per element, each path is within
  one bf16 rounding of the exact sum plus fp32's accumulation error (tests/test_agents_stacked.py).

``DUEL2D_BF16_PATH=native`` or ``=fp32`` forces a path (tests, benchmarks, reproducing a run made
on the other kind of CPU).

Run independence (tests/test_agents_stacked.py): single-threaded (``torch.set_num_threads(1)``,
as runs train here), run r's outputs, gradients, clipped gradients and Adam updates are bitwise
the same in a stack of any size R, in fp32 and on both bf16 paths, because every op computes run r from run
r's slices alone and two CPU kernels are kept off their R-dependent paths (with several
threads MKL splits a batch of 1 and a batch of 3 differently, and the gradients differ):

- output widths are padded with zero rows to a multiple of :data:`ALIGN` (16) floats. MKL's
  batched sgemm (R >= 2) computes a 1-wide output (a gemv) differently from the single sgemm
  used when R = 1; and torch's fused CPU Adam rounds a tensor's scalar tail (numel mod 16)
  differently from its vector body. With every run's block a multiple of 16 floats no tensor
  has a tail. Padded rows get exactly zero gradient, so they stay zero and do not change
  any norm's value (its rounding can differ from the unpadded sum's).
- losses built on the outputs keep this as long as their elementwise ops round alike in
  torch's vector body and scalar tail: those used here do (``exp`` included, checked with
  B = 1000 too), but e.g. ``sigmoid`` does not, and then per-run batch sizes should be
  multiples of 32 so that a tensor's tail (numel mod 32) is never one run's own.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Protocol, TypeVar

import torch
from torch import nn

from agents.networks import Actor, Critic, gaussian_log_prob, gaussian_log_prob_entropy, mlp

ALIGN = 16  # floats per AVX-512 vector: fused Adam's vector width
PRECISIONS = ("fp32", "bf16")
BF16_PATHS = ("native", "fp32")
BF16_PATH_ENV = "DUEL2D_BF16_PATH"
# oneDNN's ISA limits (ONEDNN_MAX_CPU_ISA, or its older name DNNL_MAX_CPU_ISA) that rule out its
# bf16 kernels: every level below AVX512_CORE_BF16. The levels above it (AMX, AVX10, ...) keep them.
ISAS_WITHOUT_BF16 = frozenset({"SSE41", "AVX", "AVX2", "AVX2_VNNI", "AVX2_VNNI_2", "AVX512_CORE",
                               "AVX512_CORE_VNNI"})


def native_bf16() -> bool:
    """Whether torch multiplies bf16 in hardware here: the CPU has AVX512-BF16 or AMX, and neither
    torch's dispatch (``ATEN_CPU_CAPABILITY``) nor oneDNN's (``ONEDNN_MAX_CPU_ISA``) is limited
    below it. Under ``ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2`` any CPU runs as an AVX2 one."""
    hardware = torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
    dispatch = torch.backends.cpu.get_cpu_capability().startswith("AVX512")
    limit = (os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA") or "ALL").upper()
    return hardware and dispatch and limit not in ISAS_WITHOUT_BF16


def bf16_path() -> str:
    """The bf16 path a stack built now takes: ``$DUEL2D_BF16_PATH`` if set, else "native" where
    :func:`native_bf16`, else "fp32"."""
    forced = os.environ.get(BF16_PATH_ENV)
    if forced is not None:
        if forced not in BF16_PATHS:
            raise ValueError(f"{BF16_PATH_ENV}={forced!r}: one of {BF16_PATHS}, or unset to choose by the CPU")
        return forced
    return "native" if native_bf16() else "fp32"


def _padded(n: int) -> int:
    return -(-n // ALIGN) * ALIGN


_Built = TypeVar("_Built")


def seeded(seeds: Sequence[int], build: Callable[[], _Built]) -> list[_Built]:
    """``build()`` once per seed under ``torch.manual_seed(seed)``; the global RNG is saved and
    restored around it (``torch.random.fork_rng``), so this makes no net global draws."""
    out: list[_Built] = []
    for seed in seeds:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            out.append(build())
    return out


class _Context(Protocol):
    """What the autograd functions here use of the ``ctx`` that torch passes them."""

    saved_tensors: tuple[torch.Tensor, ...]

    def mark_dirty(self, *args: torch.Tensor) -> None: ...
    def save_for_backward(self, *tensors: torch.Tensor) -> None: ...


class _ReLU16(torch.autograd.Function):
    """In-place ReLU of a bf16 tensor on its int16 view (a bf16 is negative iff its bits are, as
    int16): the values of ``relu_`` (negative NaNs become 0), forward and backward 2-3x faster
    (measured), since torch's bf16 elementwise kernels convert to fp32 and back."""

    @staticmethod
    def forward(ctx: _Context, h: torch.Tensor) -> torch.Tensor:
        h.view(torch.int16).clamp_min_(0)
        ctx.mark_dirty(h)
        ctx.save_for_backward(h)
        return h

    @staticmethod
    def backward(ctx: _Context, grad: torch.Tensor) -> torch.Tensor:
        (out,) = ctx.saved_tensors
        grad = torch.ops.aten.threshold_backward(grad.view(torch.int16), out.view(torch.int16), 0)
        return grad.view(torch.bfloat16)


_relu16: Callable[[torch.Tensor], torch.Tensor] = _ReLU16.apply


class _RoundBF16(torch.autograd.Function):
    """x rounded to the nearest bf16 (ties to even), kept fp32; its gradient rounded alike. On the
    fp32 path it stands where the native path casts: around each operand (whose bf16 gradient a
    cast back to fp32 carries exactly) and on each matmul's result (whose gradient arrives as
    bf16), so that every gradient the backward pass computes is rounded where the native one is."""

    @staticmethod
    def forward(ctx: _Context, x: torch.Tensor) -> torch.Tensor:
        return x.to(torch.bfloat16).float()

    @staticmethod
    def backward(ctx: _Context, grad: torch.Tensor) -> torch.Tensor:
        return grad.to(torch.bfloat16).float()


_round_bf16: Callable[[torch.Tensor], torch.Tensor] = _RoundBF16.apply


def linear_native_bf16(h: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """One layer on the native path: bf16 h (R, B, in), fp32 w (R, out, in) and b (R, 1, out) -> bf16 (R, B, out)."""
    return torch.baddbmm(b.to(torch.bfloat16), h, w.to(torch.bfloat16).transpose(1, 2))


def linear_fp32_route(h: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """One layer on the fp32 path: h (R, B, in) of bf16 values in fp32 -> (R, B, out) likewise."""
    return _round_bf16(torch.baddbmm(_round_bf16(b), h, _round_bf16(w).transpose(1, 2)))


class StackedMLP(nn.Module):
    """R independent ``mlp(in_dim, out_dim, hidden_units, hidden_layers)``: x (R, B, in) -> (R, B, out).

    ``weights[i]`` is (R, out_i, in_i) and ``biases[i]`` (R, 1, out_i), with out_i padded to a
    multiple of 16 by zero rows (only the output layer's, for 128 hidden units). Built zero;
    initialise with :meth:`from_seeds` or :meth:`from_modules`.
    """

    def __init__(self, runs: int, in_dim: int, out_dim: int, hidden_units: int = 128, hidden_layers: int = 5,
                 precision: str = "fp32"):
        super().__init__()
        if precision not in PRECISIONS:
            raise ValueError(f"precision {precision!r}: one of {PRECISIONS}")
        self.bf16_path = bf16_path() if precision == "bf16" else None
        self.runs, self.in_dim, self.out_dim = runs, in_dim, out_dim
        self.hidden_units, self.hidden_layers, self.precision = hidden_units, hidden_layers, precision
        widths = [in_dim] + [_padded(hidden_units)] * hidden_layers + [_padded(out_dim)]
        self.weights = nn.ParameterList(nn.Parameter(torch.zeros(runs, o, i)) for i, o in zip(widths, widths[1:]))
        self.biases = nn.ParameterList(nn.Parameter(torch.zeros(runs, 1, o)) for o in widths[1:])

    @classmethod
    def from_modules(cls, nets: Sequence[nn.Sequential], precision: str = "fp32") -> StackedMLP:
        """Stack R networks of ``agents.networks.mlp``'s layout (run r = ``nets[r]``, exactly)."""
        linears = [m for m in nets[0] if isinstance(m, nn.Linear)]
        stacked = cls(len(nets), linears[0].in_features, linears[-1].out_features, linears[0].out_features,
                      len(linears) - 1, precision)
        for r, net in enumerate(nets):
            stacked.load_run(r, net.state_dict())
        return stacked

    @classmethod
    def from_seeds(cls, seeds: Sequence[int], in_dim: int, out_dim: int, hidden_units: int = 128,
                   hidden_layers: int = 5, out_gain: float = 1.0, precision: str = "fp32") -> StackedMLP:
        """Run r initialised exactly as ``mlp(...)`` under ``torch.manual_seed(seeds[r])``; no net global RNG draws."""
        nets = seeded(seeds, lambda: mlp(in_dim, out_dim, hidden_units, hidden_layers, out_gain))
        return cls.from_modules(nets, precision)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(R, B, in) -> (R, B, out), fp32; hidden layers ReLU."""
        last = len(self.weights) - 1
        if self.bf16_path == "native":
            h = x.to(torch.bfloat16)
            for i, (w, b) in enumerate(zip(self.weights, self.biases)):
                h = linear_native_bf16(h, w, b)
                if i < last:
                    h = _relu16(h)
            return h[..., :self.out_dim].float()
        h = _round_bf16(x) if self.bf16_path == "fp32" else x
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = linear_fp32_route(h, w, b) if self.bf16_path == "fp32" else torch.baddbmm(b, h, w.transpose(1, 2))
            if i < last:
                h = h.relu_()
        return h[..., :self.out_dim]

    def run_state_dict(self, r: int) -> dict[str, torch.Tensor]:
        """Run r's weights as the state_dict of ``agents.networks.mlp``'s Sequential (copies)."""
        state = {}
        for i, (w, b, (n_in, n_out)) in enumerate(zip(self.weights, self.biases, self._sizes())):
            state[f"{2 * i}.weight"] = w[r, :n_out, :n_in].detach().clone()
            state[f"{2 * i}.bias"] = b[r, 0, :n_out].detach().clone()
        return state

    def _sizes(self) -> list[tuple[int, int]]:
        """(in, out) of each layer, unpadded."""
        widths = [self.in_dim] + [self.hidden_units] * self.hidden_layers + [self.out_dim]
        return list(zip(widths, widths[1:]))

    @torch.no_grad()
    def load_run(self, r: int, state_dict: dict[str, torch.Tensor]) -> None:
        """Set run r from an ``agents.networks.mlp`` state_dict (the inverse of :meth:`run_state_dict`)."""
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            weight, bias = state_dict[f"{2 * i}.weight"], state_dict[f"{2 * i}.bias"]
            w[r].zero_()[:weight.shape[0], :weight.shape[1]] = weight
            b[r].zero_()[0, :bias.shape[0]] = bias

    def export(self, r: int) -> nn.Sequential:
        """Run r as a plain ``agents.networks.mlp`` (built without net global RNG draws)."""
        net = seeded([0], lambda: mlp(self.in_dim, self.out_dim, self.hidden_units, self.hidden_layers))[0]
        net.load_state_dict(self.run_state_dict(r))
        return net


class StackedCritic(nn.Module):
    """R critics V(s): obs (R, B, obs_dim) -> (R, B)."""

    def __init__(self, net: StackedMLP):
        super().__init__()
        self.net = net

    @classmethod
    def from_critics(cls, critics: Sequence[Critic], precision: str = "fp32") -> StackedCritic:
        return cls(StackedMLP.from_modules([c.net for c in critics], precision))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        value: torch.Tensor = self.net(obs).squeeze(-1)
        return value

    def load_run(self, r: int, state_dict: dict[str, torch.Tensor]) -> None:
        """Set run r from an ``agents.networks.Critic`` state_dict."""
        self.net.load_run(r, {k.removeprefix("net."): v for k, v in state_dict.items()})

    def export(self, r: int) -> Critic:
        """Run r as an ``agents.networks.Critic``."""
        n = self.net
        critic = seeded([0], lambda: Critic(n.in_dim, n.hidden_units, n.hidden_layers))[0]
        critic.net.load_state_dict(n.run_state_dict(r))
        return critic


class StackedActor(nn.Module):
    """R Gaussian actors as ``agents.networks.Actor``: obs (R, B, obs_dim) -> mean, log-std (R, B, act_dim)."""

    def __init__(self, net: StackedMLP, act_dim: int, log_std_min: float = -5.0, log_std_max: float = 0.5):
        super().__init__()
        self.net, self.act_dim = net, act_dim
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    @classmethod
    def from_actors(cls, actors: Sequence[Actor], precision: str = "fp32") -> StackedActor:
        a = actors[0]
        return cls(StackedMLP.from_modules([x.net for x in actors], precision), a.act_dim, a.log_std_min,
                   a.log_std_max)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(obs).split(self.act_dim, dim=-1)
        return mean, log_std.clamp(self.log_std_min, self.log_std_max)

    def sample(self, obs: torch.Tensor, generators: Sequence[torch.Generator]) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw actions and log-probabilities (R, B, act_dim), (R, B); run r's noise from ``generators[r]``
        (the draws ``Actor.sample`` makes for one run)."""
        mean, log_std = self(obs)
        noise = torch.stack([torch.randn(mean.shape[1:], generator=g) for g in generators])
        return mean + log_std.exp() * noise, gaussian_log_prob(noise, log_std)

    def log_prob_entropy(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """log pi(a|s) and the entropy at s, each (R, B), as ``Actor.log_prob_entropy``."""
        mean, log_std = self(obs)
        return gaussian_log_prob_entropy(mean, log_std, actions)

    def load_run(self, r: int, state_dict: dict[str, torch.Tensor]) -> None:
        """Set run r from an ``agents.networks.Actor`` state_dict."""
        self.net.load_run(r, {k.removeprefix("net."): v for k, v in state_dict.items()})

    def export(self, r: int) -> Actor:
        """Run r as an ``agents.networks.Actor`` (``league.policy.save_policy`` takes it)."""
        n = self.net
        actor = seeded([0], lambda: Actor(n.in_dim, self.act_dim, n.hidden_units, n.hidden_layers,
                                          self.log_std_min, self.log_std_max))[0]
        actor.net.load_state_dict(n.run_state_dict(r))
        return actor


StackedNet = StackedMLP | StackedActor | StackedCritic  # every stack exports and loads run r (export, load_run)
