"""The wording that the study's outputs share (the report's sections, the sweep's and the commands' lines):
a number as a table cell, a count with its noun."""

from __future__ import annotations

import math


def cell(x: float | None, spec: str = ".3f") -> str:
    """``x`` formatted by ``spec``; ``n/a`` where it is missing or not finite."""
    return "n/a" if x is None or not math.isfinite(x) else format(x, spec)


def plural(n: int, noun: str) -> str:
    """``1 run``, ``2 runs``."""
    return f"{n:,} {noun}{'' if n == 1 else 's'}"
