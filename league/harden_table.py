"""``rounds.csv`` and ``rounds.png`` of a hardening directory (league/harden_train.py).

Per round, the exploiters' final win, loss and draw rates against B_{k-1} (mean over
exploiters, min and max of the win rate), and B_k's rates in seat b against the start and
each scripted partner, ``eval_episodes`` fixed-seed episodes each (the same arenas every
round); ``rounds.png`` plots both against k.
"""

from __future__ import annotations

import copy
import csv
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import TrainConfig
from agents.evaluation import evaluate_together
from agents.networks import Actor, ActorPolicy
from agents.run.storage import write_csv
from duel2d.physics import DuelConfig
from duel2d.scripted import make_policy
from league.harden import HardeningConfig
from league.partners import SCRIPTED_PARTNERS

RATES = ("win_rate", "loss_rate", "draw_rate")
PARTNERS = ("start",) + SCRIPTED_PARTNERS
ROUND_COLUMNS = ("round", "b", "b_episodes", "exploiters", "exploiter_win_rate", "exploiter_loss_rate",
                 "exploiter_draw_rate", "exploiter_win_min", "exploiter_win_max",
                 *(f"vs_{p}_{r}" for p in PARTNERS for r in RATES))


def exploiter_row(k: int, rates: list[dict[str, float]]) -> dict[str, Any]:
    """Round k's exploiters: the mean of their final rates against B_{k-1}, the least and most wins."""
    wins = [r["win_rate"] for r in rates]
    return {"round": k, "exploiters": len(rates),
            **{f"exploiter_{r}": float(np.mean([e[r] for e in rates])) for r in RATES},
            "exploiter_win_min": min(wins), "exploiter_win_max": max(wins)}


def b_row(k: int, actor: Actor, episodes: int, b0: Actor, b_hp: TrainConfig, cfg: HardeningConfig,
          duel_config: DuelConfig) -> dict[str, Any]:
    """B_k in seat b against the start and each scripted partner: evaluation 0 of ``eval_episodes`` arenas
    (agents.evaluation.evaluate_together), the same arenas and partner seeds for every k."""
    hp = b_hp.replace(eval_episodes=cfg.eval_episodes)
    row: dict[str, Any] = {"round": k, "b": f"b_{k:02d}", "b_episodes": episodes}
    for partner in PARTNERS:
        make = ((lambda s: ActorPolicy(copy.deepcopy(b0), seed=s)) if partner == "start"
                else (lambda s, name=partner: make_policy(name, s, duel_config)))
        rates = evaluate_together([(actor, 0)], make, hp, duel_config, seat="b")[0]
        row.update({f"vs_{partner}_{r}": rates[r] for r in RATES})
    return row


def summary_line(row: dict[str, Any]) -> str:
    """The round's line on stderr (with the progress bars)."""
    line = (f"hardening round {row['round']}: exploiters won {row['exploiter_win_rate']:.3f} "
            f"({row['exploiter_win_min']:.3f} to {row['exploiter_win_max']:.3f}) against B_{row['round'] - 1:02d}")
    if "b" not in row:
        return line + "; no B trained (stop rule, or the final B measured)"
    return line + "; " + ", ".join(f"{row['b']} wins {row[f'vs_{p}_win_rate']:.3f} vs {p}" for p in PARTNERS)


def write_rounds_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    return write_csv(path, ROUND_COLUMNS, rows)


def plot_rounds(csv_path: Path, png_path: Path) -> None:
    """Left: how often fresh exploiters beat B_k (mean, min-max band); right: B_k against the fixed partners."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with csv_path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    figure = Figure(figsize=(11, 4))
    FigureCanvasAgg(figure)
    left, right = figure.subplots(1, 2, sharex=True, sharey=True)
    measured = [r for r in rows if r["exploiter_win_rate"]]
    x = [int(r["round"]) - 1 for r in measured]  # round k's exploiters measure B_{k-1}
    if measured:
        left.fill_between(x, [float(r["exploiter_win_min"]) for r in measured],
                          [float(r["exploiter_win_max"]) for r in measured], color="tab:green", alpha=0.2,
                          label="win rate, min to max")
        for key, colour in zip(RATES, ("tab:green", "tab:red", "tab:gray")):
            left.plot(x, [float(r[f"exploiter_{key}"]) for r in measured], "o-", color=colour,
                      label=key.replace("_", " ") + ", mean")
    left.set_title("Fresh exploiters (seat a) against B_k: exploitability")
    trained = [r for r in rows if r["b"]]
    xb = [int(r["round"]) for r in trained]
    for partner, colour in zip(PARTNERS, ("tab:blue", "tab:orange", "tab:purple")):
        right.plot(xb, [float(r[f"vs_{partner}_win_rate"]) for r in trained], "o-", color=colour,
                   label=f"win rate vs {partner}")
        right.plot(xb, [float(r[f"vs_{partner}_loss_rate"]) for r in trained], "x--", color=colour, alpha=0.6,
                   label=f"loss rate vs {partner}")
    right.set_title("B_k (seat b) against the start (B_0) and the scripted partners")
    last = max(x + xb)
    for ax in (left, right):
        ax.set_xlabel("k (B_k: B after hardening round k)")
        ax.set_xticks(range(last + 1))
        ax.set_xlim(-0.25, last + 0.25)
        ax.set_ylim(0, 1)
        ax.legend(fontsize=7)
    left.set_ylabel("final rate")
    figure.tight_layout()
    figure.savefig(png_path, dpi=120)
