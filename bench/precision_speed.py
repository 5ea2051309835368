"""Whether bf16 pays on this CPU: the update step of a cohort in fp32 against bf16.

Run: ``python bench/precision_speed.py`` (single-threaded torch; 33 s on an AMD EPYC with AVX2, where
torch emulates bf16, less where the CPU multiplies bf16 in hardware).

bf16 networks (the ``paper`` and ``hard`` presets, configs/league.toml) are fast only where the CPU
has AVX512-BF16 or AMX (``agents.stacked.native_bf16``); elsewhere torch emulates the bf16 matmuls
and the trainer warns. This prints the CPU's capability, a 512 x 512 GEMM's rate in both dtypes,
and bench/cohort_speed.py's ``stacked fp32`` / ``stacked bf16`` update step (VBRS's actor and two
critics, 1024 samples per run) for a cohort of R runs, with the bf16 step's time as a multiple of
fp32's. Rounds interleave the two; figures are medians over rounds, the ratio the median of
per-round ratios.
"""

from __future__ import annotations

import argparse
import statistics

import torch
from cohort_speed import gemm_gflops, samples_per_second, stacked_step

from agents.stacked import native_bf16


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=2, help="timed update steps per precision and round")
    parser.add_argument("--runs", type=int, default=10, help="cohort size R")
    args = parser.parse_args()
    torch.set_num_threads(1)
    steps = {precision: stacked_step(args.runs, precision) for precision in ("fp32", "bf16")}
    for step in steps.values():
        step()  # warm-up (allocations, oneDNN primitive caches)
    gemm: dict[str, list[float]] = {"fp32": [], "bf16": []}
    rate: dict[str, list[float]] = {"fp32": [], "bf16": []}
    for _ in range(args.rounds):
        for precision, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16)):
            gemm[precision].append(gemm_gflops(dtype, size=512))
            rate[precision].append(samples_per_second(steps[precision], args.runs, args.steps))
    slowdown = statistics.median(f / b for f, b in zip(rate["fp32"], rate["bf16"]))
    print(f"torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()}, "
          f"bf16 in hardware (AVX512-BF16 or AMX): {'yes' if native_bf16() else 'no'}")
    print(f"512 x 512 GEMM: fp32 {statistics.median(gemm['fp32']):.1f} GFLOP/s, "
          f"bf16 {statistics.median(gemm['bf16']):.1f} GFLOP/s")
    for precision in ("fp32", "bf16"):
        print(f"stacked {precision} R={args.runs} update step: {statistics.median(rate[precision]):.0f} samples/s")
    print(f"a bf16 step takes {slowdown:.2f}x an fp32 step's time ({args.rounds} rounds x {args.steps} steps)")


if __name__ == "__main__":
    main()
