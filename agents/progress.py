"""Progress on a terminal: one rule for when to show it, one status line."""

from __future__ import annotations

import os
import sys
import time


def hms(seconds: float) -> str:
    """A duration as hours:minutes:seconds, e.g. 1:34:35."""
    seconds = int(round(max(seconds, 0.0)))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def progress_enabled(quiet: bool) -> bool:
    """Show progress unless asked not to, off a terminal (stderr) or under CI."""
    return not quiet and sys.stderr.isatty() and not os.environ.get("CI")


class StatusLine:
    """A status line on stderr, rewritten in place (carriage returns) while ``enabled``."""

    def __init__(self, quiet: bool):
        self.enabled = progress_enabled(quiet)
        self.width = 0

    def write(self, line: str) -> None:
        if self.enabled:
            self.width = max(self.width, len(line))
            sys.stderr.write("\r" + line.ljust(self.width))
            sys.stderr.flush()

    def message(self, text: str) -> None:
        """A line of its own (printed whether or not the status line is shown), above the status line."""
        if self.enabled:
            sys.stderr.write("\r" + " " * self.width + "\r")
        print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


class Progress(StatusLine):
    """The progress bar of one training run: episodes, last evaluation's win rate, beta, speed."""

    def __init__(self, total: int, label: str, quiet: bool):
        super().__init__(quiet)
        self.total, self.label = total, label
        self.start, self.start_steps = time.perf_counter(), None

    def show(self, episodes: int, env_steps: int, win_rate: float, beta: float) -> None:
        if not self.enabled:
            return
        if self.start_steps is None:
            self.start_steps, self.start = env_steps, time.perf_counter()
            rate = 0.0
        else:
            rate = (env_steps - self.start_steps) / max(time.perf_counter() - self.start, 1e-9)
        self.write(f"{self.label}: episodes {episodes}/{self.total} | win {win_rate:.2f} | beta {beta:.5f} | "
                  f"{rate:,.0f} steps/s")
