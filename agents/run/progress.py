"""Progress on a terminal: one rule for when to show it, a status line, a training run's bar (tqdm);
off a terminal (a background job's log), the same line printed every few minutes."""

from __future__ import annotations

import os
import sys
import time

from tqdm import tqdm


def hms(seconds: float) -> str:
    """A duration as hours:minutes:seconds, e.g. 1:34:35."""
    seconds = int(round(max(seconds, 0.0)))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


LOG_INTERVAL_S = 300.0   # off a terminal, a progress line at most this often


def progress_enabled(quiet: bool) -> bool:
    """Show progress unless asked not to, off a terminal (stderr) or under CI."""
    return not quiet and sys.stderr.isatty() and not os.environ.get("CI")


class LogLines:
    """Where the status line is not shown but progress was not turned off (stderr redirected to a file,
    not under CI): whether a plain line is due, one per LOG_INTERVAL_S."""

    def __init__(self, quiet: bool):
        self.on = not quiet and not progress_enabled(quiet) and not os.environ.get("CI")
        self.last = time.perf_counter()

    def due(self) -> bool:
        if not self.on or time.perf_counter() - self.last < LOG_INTERVAL_S:
            return False
        self.last = time.perf_counter()
        return True


def log_line(text: str) -> None:
    print(time.strftime("%Y-%m-%d %H:%M:%S ") + text, file=sys.stderr, flush=True)


class StatusLine:
    """A status line on stderr, rewritten in place while ``enabled`` (a tqdm bar showing its text alone)."""

    def __init__(self, quiet: bool):
        self.enabled = progress_enabled(quiet)
        self.logs = LogLines(quiet)
        self.bar = tqdm(file=sys.stderr, bar_format="{desc}", disable=not self.enabled, dynamic_ncols=True)

    @property
    def shown(self) -> bool:
        """Whether anything written is shown, now or in a later log line (else callers can skip composing it)."""
        return self.enabled or self.logs.on

    def write(self, line: str) -> None:
        self.bar.set_description_str(line)
        if self.logs.due():
            log_line(line)

    def message(self, text: str) -> None:
        """A line of its own (printed whether or not the status line is shown), above the status line."""
        tqdm.write(text, file=sys.stderr)
        sys.stderr.flush()

    def close(self) -> None:
        self.bar.close()


class Progress:
    """The progress bar of training runs: their episodes of ``total`` (``done`` of them before this
    process), the last evaluation's win rate, beta, and env steps per second."""

    def __init__(self, total: int, label: str, quiet: bool, done: int = 0):
        self.enabled = progress_enabled(quiet)
        self.logs = LogLines(quiet)
        self.total, self.label = total, label
        self.bar = tqdm(total=total, initial=done, desc=label, unit="episode", file=sys.stderr,
                        disable=not self.enabled, dynamic_ncols=True, mininterval=0)
        self.start = time.perf_counter()
        self.start_steps: int | None = None  # env steps at the first show, where the rate counts from

    def show(self, episodes: int, env_steps: int, win_rate: float, beta: float) -> None:
        if not (self.enabled or self.logs.on):
            return
        if self.start_steps is None:
            self.start_steps, self.start = env_steps, time.perf_counter()
            rate = 0.0
        else:
            rate = (env_steps - self.start_steps) / max(time.perf_counter() - self.start, 1e-9)
        postfix = f"win {win_rate:.2f}, beta {beta:.5f}, {rate:,.0f} steps/s"
        if self.logs.due():
            log_line(f"{self.label}: {episodes:,}/{self.total:,} episodes, {postfix}")
        self.bar.set_postfix_str(postfix, refresh=False)
        self.bar.update(episodes - self.bar.n)

    def close(self) -> None:
        self.bar.close()
