"""The report's figures: curves of the evaluation columns over training episodes, mean and band over seeds.

Win-rate curves of the main methods, zooms on the first and last episodes (the window of
study.report.window), beta_k and c_k of dynamic VBRS, its ablations, the beta_max sweep
and J_hat, each a PNG in the study directory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from study import stats
from study.grid import MAIN_METHODS, ablation
from study.report.tables import VBRS_BASELINE
from study.report.window import early_window
from study.studydir import DEFAULT_BETA_MAX, RunData, Study, dynamic_groups


def curve(runs: list[RunData], column: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Mean and 95% t-interval over seeds at the evaluation episodes every run has."""
    runs = [r for r in runs if column in r.columns and r.episodes.size]
    if not runs:
        return None
    common = runs[0].episodes
    for run in runs[1:]:
        common = np.intersect1d(common, run.episodes)
    if not common.size:
        return None
    values = np.stack([r.columns[column][np.searchsorted(r.episodes, common)] for r in runs])
    mean = values.mean(axis=0)
    bands = np.array([stats.t_interval(values[:, i]) for i in range(common.size)])
    return common, mean, bands[:, 0], bands[:, 1]


@dataclass
class Figure:
    file: str
    caption: str


class Plotter:
    def __init__(self, study: Study):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        self.plt = plt
        self.study = study
        palette = matplotlib.color_sequences["tab10"]
        self.colors = {g: palette[i % len(palette)] for i, g in enumerate(study.groups)}

    def draw(self, file: str, series: list[tuple[str, str]], column: str, ylabel: str, title: str,
             xlim: tuple[float, float] | None = None, ylim: tuple[float, float] | None = None,
             within: tuple[float, float] | None = None) -> bool:
        """One line and band per (group, label); bands clipped to ``within`` (a rate's [0, 1]);
        False when nothing could be drawn."""
        fig, ax = self.plt.subplots(figsize=(8, 4.8))
        drawn = False
        for group, label in series:
            runs = list(self.study.finished(group).values())
            result = curve(runs, column)
            if result is None:
                continue
            x, mean, low, high = result
            if xlim is not None:
                keep = (x >= xlim[0]) & (x <= xlim[1])
                x, mean, low, high = x[keep], mean[keep], low[keep], high[keep]
                if not x.size:
                    continue
            color = self.colors.get(group)
            marker = "o" if x.size <= 25 else None
            ax.plot(x, mean, color=color, marker=marker, markersize=3, lw=1.4, label=f"{label} (n={len(runs)})")
            if within is not None:
                low, high = np.clip(low, *within), np.clip(high, *within)
            if np.isfinite(low).any():
                ax.fill_between(x, low, high, color=color, alpha=0.18, lw=0)
            drawn = True
        if drawn:
            ax.set_xlabel("training episodes")
            ax.set_ylabel(ylabel)
            ax.set_title(title)
            if xlim is not None:
                ax.set_xlim(*xlim)
            if ylim is not None:
                ax.set_ylim(*ylim)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="best")
            fig.tight_layout()
            fig.savefig(self.study.root / file, dpi=110)
        self.plt.close(fig)
        return drawn


def make_figures(study: Study) -> tuple[list[Figure], list[str]]:
    """Draw every figure; returns those drawn and a line for each that had no data."""
    plot = Plotter(study)
    main = [(g, g) for g in study.groups if g in MAIN_METHODS]
    dynamic = dynamic_groups(study)
    sweep = [(g, b) for g, b in dynamic if ablation(g) is None]
    ablations = [(g, g) for g in study.groups if ablation(g) is not None]
    win = (-0.02, 1.02)
    figures, missing = [], []
    band = "mean over seeds, band: 95% t-interval"
    win_band = band + ", drawn within [0, 1]"

    def add(ok: bool, file: str, caption: str, what: str) -> None:
        if ok:
            figures.append(Figure(file, caption))
        else:
            missing.append(f"{what}: no finished runs to draw")

    add(plot.draw("win_rate.png", main, "win_rate", "win rate", "Evaluation win rate", ylim=win, within=(0, 1)),
        "win_rate.png", f"Win rate of every method against training episodes ({win_band}).", "win-rate curves")
    zoom = early_window(study)
    if zoom.length:
        width, length = zoom.width, zoom.length
        span = "" if not zoom.first_note else f", episodes 0 to {width:,.0f} of {length:,}"
        add(plot.draw("win_rate_first.png", main, "win_rate", "win rate",
                      f"First {width:,.0f} episodes", xlim=(0, width), ylim=win, within=(0, 1)),
            "win_rate_first.png", f"Zoom on the first {width:,.0f} training episodes{span} ({win_band})."
                                  f"{zoom.first_note}", "zoom on the first episodes")
        span = "" if not zoom.last_note else f", episodes {length - width:,.0f} to {length:,} of {length:,}"
        add(plot.draw("win_rate_last.png", main, "win_rate", "win rate",
                      f"Last {width:,.0f} episodes", xlim=(length - width, length), ylim=win,
                      within=(0, 1)),
            "win_rate_last.png", f"Zoom on the last {width:,.0f} training episodes{span} ({win_band})."
                                 f"{zoom.last_note}", "zoom on the last episodes")
    add(plot.draw("beta.png", [(g, f"{g} (beta_max {b:g})") for g, b in dynamic], "beta", "beta_k",
                  "beta of dynamic VBRS"),
        "beta.png", f"The applied coefficient beta_k of dynamic VBRS at each evaluation ({band}).",
        "beta of dynamic VBRS")
    if ablations:
        add(plot.draw("ablations.png", [(VBRS_BASELINE, VBRS_BASELINE)] * (VBRS_BASELINE in study.groups)
                      + ablations, "win_rate", "win rate", "Ablations of dynamic VBRS", ylim=win, within=(0, 1)),
            "ablations.png", f"Win rate of each ablation group (`<method>-<key>=<value>`: one key of the "
                             f"method's table set) beside dynamic `vbrs` ({win_band}).", "ablations")
    add(plot.draw("beta_max_sweep.png", [(g, f"beta_max = {b:g}") for g, b in sweep], "win_rate", "win rate",
                  "beta_max sweep (dynamic VBRS)", ylim=win, within=(0, 1)),
        "beta_max_sweep.png", f"Win rate of dynamic VBRS for each beta_max of the sweep ({win_band}); beta_max = "
                              f"{dict(sweep).get(VBRS_BASELINE, DEFAULT_BETA_MAX):g} is the plain `vbrs` run.",
        "beta_max sweep")
    add(plot.draw("confidence.png", [(g, f"{g} (beta_max {b:g})") for g, b in dynamic], "confidence", "c_k",
                  "Confidence c_k = exp(-Lbar_k / L_0) of dynamic VBRS", ylim=(-0.02, 1.02), within=(0, 1)),
        "confidence.png", f"The confidence c_k = exp(-Lbar_k / L_0) that sets dynamic VBRS's target beta*_k = "
                          f"beta_max c_k, from each run's train.csv at its evaluation episodes ({band}, clipped "
                          f"to [0, 1]). Near 1, dynamic and fixed beta barely differ.",
        "confidence of dynamic VBRS (train.csv)")
    add(plot.draw("j_hat.png", main, "j_hat", "J_hat (discounted return under r)", "Evaluation J_hat"),
        "j_hat.png", f"J_hat, the mean discounted return under the preset reward r, of every method ({band}).",
        "J_hat curves")
    return figures, missing
