"""Cohort speed: one update step of VBRS's three networks for R runs at once (agents/stacked.py).

Run: ``python bench/cohort_speed.py`` (single-threaded torch; about 15 s a round;
``--compile`` adds torch.compile variants and up to a few minutes of compilation).

One step, per run, on a 1024-sample minibatch: each of two critics (VBRS's V_m and V_x) takes
its masked-TD minibatch step as agents/critic.py (a no-grad V(s') for the target, then V(s)
forward and backward, gradient-norm clip 0.5, Adam), then the actor takes PPO's step as
agents/actor.py (clipped surrogate and entropy bonus, forward and backward, clip, Adam); 5 x 128
ReLU networks. ``samples/s`` = R x 1024 / step time.

- ``nn fp32`` (the baseline, R = 1): agents.networks modules with torch's fused Adam and
  ``clip_grad_norm_``. R single runs take R times as long, so its samples/s is theirs too.
- ``nn bf16 autocast`` (R = 1): the same under ``torch.autocast("cpu", torch.bfloat16)``.
- ``stacked fp32`` / ``stacked bf16``: agents.stacked (baddbmm with the bias fused, bf16
  activations between layers, ReLU in place on their int16 view) with agents.optim's
  StackedAdam (per-run clipping, one fused Adam per network); ``stacked bf16 R=1, 2, 4``: the same for smaller cohorts.
- ``torch.func``: ``stack_module_state`` + ``vmap(functional_call)`` of agents.networks' mlp over
  the same stacked parameters (its clipping and Adam agents.optim's).
- the ladder of cheap fixes at R = 10, bf16: ``bmm, bias add, ReLU out of place``, then
  ``+ bias fused into baddbmm``, ``+ ReLU in place`` (torch's bf16 relu_), and agents.stacked
  (``+`` the int16-view ReLU); beside them ``fp32 activations`` (each layer's output cast back
  to fp32, bias and ReLU in fp32) and ``as chunks of c`` (R / c stacks of c runs each, stepped
  in turn, so that a stack's activations stay in the 2 MiB L2).
- ``--compile``: ``torch.compile`` of each stacked network (falls back to a note if it fails),
  and whether a compiled stack keeps run r bitwise the same at R = 1 and R = 3.
- ``--profile``: the share of a ``stacked bf16`` step's time by kind of op.

Times are this process's CPU time (single-threaded, so the time it computed, not the time
other jobs on the machine held its core; memory-bandwidth contention still shows). Rounds
interleave the variants, the baseline is timed at the start and end of each round; each figure
is the median over rounds, each ratio the median of per-round ratios to the baseline. GFLOP/s
counts the useful matmul FLOPs (unpadded layer widths; forward 2 m k n per layer, backward
twice that less the first layer's input gradient) per second, and is given as a fraction of a
2048 x 2048 bf16 matmul timed in the same rounds (fp32's rate printed beside it).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from collections.abc import Callable

import torch
from torch import nn

from agents import stacked
from agents.gae import td_target
from agents.networks import Actor, Critic
from agents.optim import StackedAdam
from agents.runaxis import RunAxis
from agents.stacked import StackedActor, StackedCritic, StackedMLP

OBS, ACT, B = 28, 2, 1024
GAMMA, CLIP, ENT, MAX_NORM = 0.99, 0.2, 0.005, 0.5


def gemm_gflops(dtype: torch.dtype, size: int = 2048, repeats: int = 5) -> float:
    a, b = torch.randn(size, size).to(dtype), torch.randn(size, size).to(dtype)
    a @ b
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - start)
    return 2 * size ** 3 / statistics.median(times) / 1e9


def mlp_flops(in_dim: int, out_dim: int, hidden: int = 128, layers: int = 5, backward: bool = True) -> int:
    """Matmul FLOPs per sample of one mlp: forward, plus weight and input gradients with ``backward``."""
    widths = [in_dim] + [hidden] * layers + [out_dim]
    forward = sum(2 * i * o for i, o in zip(widths, widths[1:]))
    return 3 * forward - 2 * in_dim * hidden if backward else forward


STEP_FLOPS = B * (mlp_flops(OBS, 2 * ACT) + 2 * (mlp_flops(OBS, 1) + mlp_flops(OBS, 1, backward=False)))


def minibatch(runs: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """A fixed random minibatch per run, (R, B, ...)."""
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.randn(runs, B, OBS, generator=g), "next_obs": torch.randn(runs, B, OBS, generator=g),
            "rewards": torch.randn(runs, B, generator=g),
            "terminated": (torch.rand(runs, B, generator=g) < 0.02).float(),
            "actions": torch.randn(runs, B, ACT, generator=g), "logprobs": torch.randn(runs, B, generator=g) - 2.0,
            "advantages": torch.randn(runs, B, generator=g)}


# --- the step, for plain modules (one run) and for stacks (R runs) ------------------------

def critic_loss(critic: nn.Module, d: dict, forward: Callable = lambda f: f()) -> torch.Tensor:
    with torch.no_grad():
        target = td_target(d["rewards"], forward(lambda: critic(d["next_obs"])), d["terminated"], GAMMA)
    return (forward(lambda: critic(d["obs"])) - target).square().mean(-1)


def actor_loss(actor: nn.Module, d: dict, forward: Callable = lambda f: f()) -> torch.Tensor:
    newlogp, entropy = forward(lambda: actor.log_prob_entropy(d["obs"], d["actions"]))
    ratio = (newlogp - d["logprobs"]).exp()
    adv = d["advantages"]
    adv = (adv - adv.mean(-1, keepdim=True)) / (adv.std(-1, keepdim=True) + 1e-8)
    pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1.0 - CLIP, 1.0 + CLIP)).mean(-1)
    return pg_loss - ENT * entropy.mean(-1)


def nn_step(bf16: bool) -> Callable[[], None]:
    """A single run: agents.networks modules, torch's fused Adam (eps 1e-5) and gradient clip."""
    actor, c1, c2 = Actor(OBS, ACT), Critic(OBS), Critic(OBS)
    opts = [torch.optim.Adam(net.parameters(), lr=lr, eps=1e-5, fused=True)
            for net, lr in ((actor, 3e-4), (c1, 1e-3), (c2, 1e-3))]
    d = {k: v[0] for k, v in minibatch(1).items()}

    def forward(f):
        if not bf16:
            return f()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = f()
        return tuple(o.float() for o in out) if isinstance(out, tuple) else out.float()

    def clipped_step(opt: torch.optim.Optimizer, net: nn.Module, loss: torch.Tensor) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), MAX_NORM)
        opt.step()

    def step():
        for critic, opt in ((c1, opts[1]), (c2, opts[2])):
            clipped_step(opt, critic, critic_loss(critic, d, forward))
        clipped_step(opts[0], actor, actor_loss(actor, d, forward))
    return step


def stacked_opts(runs: int, actor: nn.Module, c1: nn.Module, c2: nn.Module) -> list[StackedAdam]:
    """The cohort's optimisers of the actor and both critics (agents.optim), every run training."""
    axis = RunAxis(range(runs))
    return [StackedAdam(net, lr, MAX_NORM, axis) for net, lr in ((actor, 3e-4), (c1, 1e-3), (c2, 1e-3))]


def stacked_nets(runs: int, precision: str, mlp_class: type = StackedMLP) -> tuple[nn.Module, nn.Module, nn.Module]:
    """Actor and two critics of R runs, run r's seeded r."""
    nets = stacked.seeded(range(runs), lambda: (Actor(OBS, ACT), Critic(OBS), Critic(OBS)))
    actor = StackedActor(mlp_class.from_modules([n[0].net for n in nets], precision), ACT)
    critics = [StackedCritic(mlp_class.from_modules([n[i].net for n in nets], precision)) for i in (1, 2)]
    return actor, critics[0], critics[1]


def stacked_step(runs: int, precision: str = "bf16", chunk: int | None = None, mlp_class: type = StackedMLP,
                 wrap: Callable[[nn.Module], nn.Module] | None = None) -> Callable[[], None]:
    """R runs as stacks of ``chunk`` runs (default: one stack), each stepped in turn."""
    chunk = chunk or runs
    data = minibatch(runs)
    parts = []
    for start in range(0, runs, chunk):
        actor, c1, c2 = stacked_nets(min(chunk, runs - start), precision, mlp_class)
        if wrap is not None:
            actor.net, c1.net, c2.net = wrap(actor.net), wrap(c1.net), wrap(c2.net)
        opts = stacked_opts(min(chunk, runs - start), actor, c1, c2)
        parts.append((actor, c1, c2, opts, {k: v[start:start + chunk] for k, v in data.items()}))

    def step():
        for actor, c1, c2, opts, d in parts:
            for critic, opt in ((c1, opts[1]), (c2, opts[2])):
                opt.step(critic_loss(critic, d))
            opts[0].step(actor_loss(actor, d))
    return step


# --- alternative formulations (the cheap fixes measured against agents.stacked) ----------

class VariantMLP(StackedMLP):
    """agents.stacked's bf16 forward with some of its fixes undone (the ladder of cheap fixes)."""

    fused_bias, in_place, int16_relu, bf16_activations = True, True, True, True

    def forward(self, x):
        h, last = x, len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h, w = h.to(torch.bfloat16), w.to(torch.bfloat16).transpose(1, 2)
            if not self.bf16_activations:
                h = torch.bmm(h, w).float() + b
            elif self.fused_bias:
                h = torch.baddbmm(b.to(torch.bfloat16), h, w)
            else:
                h = torch.bmm(h, w) + b.to(torch.bfloat16)
            if i < last:
                if self.int16_relu and h.dtype == torch.bfloat16:
                    h = stacked._relu16(h)
                else:
                    h = h.relu_() if self.in_place else torch.relu(h)
        return h[..., :self.out_dim].float()


def variant(**fixes: bool) -> type:
    return type("VariantMLP", (VariantMLP,), fixes)


LADDER = {  # each adds one fix to the one above; agents.stacked is the last
    "bmm, bias add, ReLU out of place": variant(fused_bias=False, in_place=False, int16_relu=False),
    "+ bias fused into baddbmm": variant(in_place=False, int16_relu=False),
    "+ ReLU in place": variant(int16_relu=False),
    "fp32 activations (bias, ReLU fp32)": variant(bf16_activations=False, int16_relu=False),
}


class FuncMLP(nn.Module):
    """torch.func: ``vmap(functional_call)`` of one mlp over parameters stacked by ``stack_module_state``."""

    def __init__(self, nets, precision):
        super().__init__()
        params, _ = torch.func.stack_module_state(nets)
        self.names = list(params)
        self.stacked = nn.ParameterList(nn.Parameter(params[k].detach().clone()) for k in self.names)
        self.base = copy.deepcopy(nets[0]).to("meta")
        self.precision = precision

    def forward(self, x):
        params = dict(zip(self.names, self.stacked))
        if self.precision == "bf16":
            params, x = {k: v.to(torch.bfloat16) for k, v in params.items()}, x.to(torch.bfloat16)
        call = lambda p, xx: torch.func.functional_call(self.base, p, (xx,))  # noqa: E731
        return torch.func.vmap(call)(params, x).float()


def func_step(runs: int, precision: str) -> Callable[[], None]:
    nets = stacked.seeded(range(runs), lambda: (Actor(OBS, ACT), Critic(OBS), Critic(OBS)))
    actor = StackedActor(FuncMLP([n[0].net for n in nets], precision), ACT)
    c1, c2 = (StackedCritic(FuncMLP([n[i].net for n in nets], precision)) for i in (1, 2))
    opts = stacked_opts(runs, actor, c1, c2)
    d = minibatch(runs)

    def step():
        for critic, opt in ((c1, opts[1]), (c2, opts[2])):
            opt.step(critic_loss(critic, d))
        opts[0].step(actor_loss(actor, d))
    return step


def compiled(net: nn.Module) -> nn.Module:
    return torch.compile(net)


def compiled_bitwise() -> str:
    """Whether a compiled stack computes run r bitwise alike at R = 1 and R = 3 (forward, gradients)."""
    results = []
    for seeds, r in (([5], 0), ([3, 5, 7], 1)):
        nets = stacked.seeded(seeds, lambda: Critic(OBS))
        critic = StackedCritic(torch.compile(variant(int16_relu=False).from_modules([c.net for c in nets], "bf16")))
        d = {k: torch.stack([minibatch(1, seed)[k][0] for seed in seeds]) for k in ("obs", "next_obs", "rewards",
                                                                                    "terminated")}
        loss = critic_loss(critic, d)
        loss.sum().backward()
        results.append([loss[r].detach()] + [p.grad[r] for p in critic.parameters()])
    same = all(torch.equal(a, b) for a, b in zip(*results))
    return "bitwise identical" if same else "NOT bitwise identical"


# --- timing ------------------------------------------------------------------------------

def samples_per_second(step: Callable[[], None], runs: int, steps: int) -> float:
    """Samples per second of this process's CPU time (single-threaded: the time it computed,
    not the time other jobs on the machine held its core)."""
    start = time.process_time()
    for _ in range(steps):
        step()
    return steps * runs * B / (time.process_time() - start)


def profile_breakdown(step: Callable[[], None], steps: int = 3) -> str:
    """Shares of a step's time by kind of op (torch.profiler, self CPU time)."""
    from torch.profiler import profile
    kinds = {"matmul (bmm, baddbmm)": ("aten::bmm", "aten::baddbmm", "aten::mm", "aten::addmm"),
             "ReLU forward and backward": ("aten::clamp_min_", "aten::threshold_backward", "aten::relu_",
                                           "aten::relu", "aten::clamp_min"),
             "copies: bias broadcast, casts": ("aten::copy_", "aten::_to_copy", "aten::to"),
             "bias-gradient sums": ("aten::sum",),
             "Adam": ("aten::_fused_adam_",),
             "clipping norms": ("aten::linalg_vector_norm",)}
    step()
    with profile() as prof:
        for _ in range(steps):
            step()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    shares = {kind: sum(e.self_cpu_time_total for e in events if e.key in names) / total
              for kind, names in kinds.items()}
    shares["everything else (loss ops, autograd and Python overhead, allocation)"] = 1 - sum(shares.values())
    return "; ".join(f"{k} {v:.0%}" for k, v in shares.items())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=4, help="timed steps per variant and round")
    parser.add_argument("--runs", type=int, default=10, help="cohort size R of the stacked variants")
    parser.add_argument("--compile", action="store_true", help="add torch.compile variants")
    parser.add_argument("--profile", action="store_true", help="print where a stacked bf16 step spends its time")
    args = parser.parse_args()
    torch.set_num_threads(1)
    R = args.runs
    variants: dict[str, tuple[int, Callable[[], None]]] = {
        "nn fp32 (baseline)": (1, nn_step(False)),
        "nn bf16 autocast": (1, nn_step(True)),
        f"stacked fp32 R={R}": (R, stacked_step(R, "fp32")),
        f"stacked bf16 R={R}": (R, stacked_step(R, "bf16")),
        f"torch.func fp32 R={R}": (R, func_step(R, "fp32")),
        f"torch.func bf16 R={R}": (R, func_step(R, "bf16")),
    }
    for label, mlp_class in LADDER.items():
        variants[f"  bf16 R={R} {label}"] = (R, stacked_step(R, "bf16", mlp_class=mlp_class))
    for chunk in (1, 2, 5):
        if chunk < R:
            variants[f"  bf16 R={R} as chunks of {chunk}"] = (R, stacked_step(R, "bf16", chunk=chunk))
    for runs in (1, 2, 4):
        if runs < R:
            variants[f"stacked bf16 R={runs}"] = (runs, stacked_step(runs, "bf16"))
    notes = []
    if args.compile:
        try:
            torch._dynamo.config.recompile_limit = 64  # one compilation per network instance and shape
            start = time.perf_counter()
            # bf16 with torch's relu_, not the int16 view: inductor fuses a plain ReLU, and handles the view slowly
            for precision, mlp_class in (("fp32", StackedMLP), ("bf16", variant(int16_relu=False))):
                step = stacked_step(R, precision, mlp_class=mlp_class, wrap=compiled)
                step()  # compiles forward and backward of the three networks
                variants[f"compiled stacked {precision} R={R}"] = (R, step)
            notes.append(f"torch.compile: {time.perf_counter() - start:.0f} s to compile; a compiled stack is "
                         f"{compiled_bitwise()} for run r at R = 1 and R = 3 (bf16 critic, forward and gradients)")
        except Exception as err:  # noqa: BLE001 (any compiler failure falls back to eager)
            notes.append(f"torch.compile failed, eager only: {type(err).__name__}: {str(err).splitlines()[0][:200]}")
    for _runs, step in variants.values():
        step()  # warm-up (allocations, oneDNN primitive caches)

    rates: dict[str, list[float]] = {name: [] for name in variants}
    baseline = variants["nn fp32 (baseline)"][1]
    fp32_gemm, bf16_gemm, base = [], [], []
    for _ in range(args.rounds):
        fp32_gemm.append(gemm_gflops(torch.float32))
        bf16_gemm.append(gemm_gflops(torch.bfloat16))
        first = samples_per_second(baseline, 1, args.steps)
        for name, (runs, step) in variants.items():
            if name != "nn fp32 (baseline)":
                rates[name].append(samples_per_second(step, runs, args.steps))
        base.append((first + samples_per_second(baseline, 1, args.steps)) / 2)
    rates["nn fp32 (baseline)"] = base
    fp32_rate, bf16_rate = statistics.median(fp32_gemm), statistics.median(bf16_gemm)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread, {args.rounds} rounds x {args.steps} steps; "
          f"minibatch {B} per run, actor + 2 critics, 5 x 128 ReLU; rates per second of process CPU time")
    print(f"2048 x 2048 GEMM: fp32 {fp32_rate:.0f} GFLOP/s, bf16 {bf16_rate:.0f} GFLOP/s "
          f"(per round: fp32 {', '.join(f'{x:.0f}' for x in fp32_gemm)}; "
          f"bf16 {', '.join(f'{x:.0f}' for x in bf16_gemm)})")
    print(f"useful matmul work per run-step: {STEP_FLOPS / 1e9:.3f} GFLOP")
    print(f"{'variant':<50} {'samples/s':>10} {'x baseline':>10} {'GFLOP/s':>8} {'of bf16 GEMM':>12}")
    for name, values in rates.items():
        rate = statistics.median(values)
        ratio = statistics.median(v / b for v, b in zip(values, base))
        gflops = rate / B * STEP_FLOPS / 1e9
        print(f"{name:<50} {rate:>10.0f} {ratio:>10.2f} {gflops:>8.0f} {gflops / bf16_rate:>12.1%}")
    for note in notes:
        print(note)
    if args.profile:
        print(f"stacked bf16 R={R}, time by kind of op: {profile_breakdown(variants[f'stacked bf16 R={R}'][1])}")


if __name__ == "__main__":
    main()
