"""Drawing the arena with matplotlib: RGB frames with no display, a window on request, GIFs."""

from __future__ import annotations

import math
import os
import sys
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from duel2d.physics import DuelConfig

if TYPE_CHECKING:
    from matplotlib.patches import Circle, Polygon, Wedge

SEAT_COLOURS = ("tab:blue", "tab:red")
# teams_v0's members, team a's then team b's, one colour per index (the first are the seats').
TEAM_COLOURS = (("tab:blue", "tab:cyan", "navy", "tab:purple"), ("tab:red", "tab:orange", "darkred", "tab:pink"))


def _pyplot_for_a_window() -> Any:
    """matplotlib's pyplot where it can open a window; else None, after one warning that says why.

    Without the warning human mode would show nothing in silence (matplotlib falls back to its agg
    backend on a machine with no display), or warn on every frame (agg where a display is set)."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        reason = "there is no display (DISPLAY and WAYLAND_DISPLAY are unset)"
    else:
        import matplotlib.pyplot as plt
        if plt.get_backend().lower() != "agg":
            return plt
        reason = "matplotlib's backend is agg, which opens no window (install a GUI toolkit such as tkinter)"
    warnings.warn(f"render_mode='human' shows nothing: {reason}; render_mode='rgb_array' returns the frames "
                  f"without a display", stacklevel=2)
    return None


class Renderer:
    """Draws frames of one arena, one agent per entry of ``colours`` (the duel's seats by default). ``human=True``
    also shows them in a pyplot window; where no window can open, it warns once and shows nothing."""

    sight_colours = {False: "tab:gray", True: "tab:green"}  # a line of sight, blocked or clear

    def __init__(self, config: DuelConfig, human: bool = False, fps: int = 10, size_px: int = 400,
                 colours: tuple[str, ...] = SEAT_COLOURS):
        # matplotlib is imported here, where something is drawn: `import duel2d` stays light without it
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle, Polygon, Rectangle, Wedge

        self.config, self.human, self.fps = config, human, fps
        self._plt = _pyplot_for_a_window() if human else None
        if self._plt is not None:
            self.figure = self._plt.figure(figsize=(4, 4), dpi=size_px / 4)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            self.figure = Figure(figsize=(4, 4), dpi=size_px / 4)
            self._canvas = FigureCanvasAgg(self.figure)
        ax = self.figure.add_axes((0.0, 0.0, 1.0, 1.0))
        low, high = config.arena
        ax.set_xlim(low, high)
        ax.set_ylim(low, high)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.add_patch(Rectangle((low, low), high - low, high - low, facecolor="#f4f4f0", edgecolor="black", lw=3))
        for xmin, xmax, ymin, ymax in config.obstacles:
            ax.add_patch(Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, facecolor="#777777"))
        self._lines: list[Any] = []  # made as frames need them
        self._cones: list[Wedge] = []
        self._discs: list[Circle] = []
        self._noses: list[Polygon] = []
        for colour in colours:
            cone = Wedge((0, 0), config.d_max, 0, 0, facecolor=colour, alpha=0.15)
            disc = Circle((0, 0), max(config.agent_radius, 0.25), facecolor=colour, edgecolor="black")
            nose = Polygon(np.zeros((3, 2)), closed=True, facecolor="black")
            for patch in (cone, disc, nose):
                ax.add_patch(patch)
            self._cones.append(cone)
            self._discs.append(disc)
            self._noses.append(nose)
        self._label = ax.text(low + 0.3, high - 0.8, "", fontsize=9)
        self._axes = ax

    def draw(self, positions: Iterable[Sequence[float]], headings: Iterable[Sequence[float]],
             can_fire: Sequence[object], step: int, lines: Sequence[tuple[Sequence[float], Sequence[float], str]] = (),
             shown: Sequence[object] | None = None) -> npt.NDArray[np.uint8] | None:
        """Draw one state; returns an H x W x 3 uint8 frame (``None`` in human mode).

        ``lines`` are dashed segments (start, end, colour), lines of sight; ``shown`` (all by default) says
        which agents are drawn."""
        r = max(self.config.agent_radius, 0.25)
        for i, ((x, y), (hx, hy)) in enumerate(zip(positions, headings)):
            for patch in (self._cones[i], self._discs[i], self._noses[i]):
                patch.set_visible(shown is None or bool(shown[i]))
            angle = math.degrees(math.atan2(hy, hx))
            self._cones[i].set_center((x, y))
            self._cones[i].set_theta1(angle - self.config.phi_max)
            self._cones[i].set_theta2(angle + self.config.phi_max)
            self._cones[i].set_alpha(0.4 if can_fire[i] else 0.15)
            self._discs[i].set_center((x, y))
            tip = (x + 2.2 * r * hx, y + 2.2 * r * hy)
            side = (-hy * r * 0.6, hx * r * 0.6)
            base = (x + r * hx, y + r * hy)
            self._noses[i].set_xy([tip, (base[0] + side[0], base[1] + side[1]), (base[0] - side[0], base[1] - side[1])])
        for k, ((x0, y0), (x1, y1), colour) in enumerate(lines):
            if k == len(self._lines):
                self._lines += self._axes.plot([], [], lw=1.5, ls="--")
            self._lines[k].set_data([x0, x1], [y0, y1])
            self._lines[k].set_color(colour)
        for k, line in enumerate(self._lines):
            line.set_visible(k < len(lines))
        self._label.set_text(f"step {step}")
        if self.human:
            if self._plt is not None:
                self._plt.figure(self.figure.number)
                self._plt.pause(1.0 / self.fps)
            return None
        # matplotlib's agg canvas is not annotated.
        self._canvas.draw()  # type: ignore[no-untyped-call]
        frame: npt.NDArray[np.uint8] = np.asarray(self._canvas.buffer_rgba())[..., :3].copy()  # type: ignore[no-untyped-call]
        return frame

    def close(self) -> None:
        if self._plt is not None:
            self._plt.close(self.figure)


def save_gif(frames: Iterable[Any], path: str | Path, fps: int = 10) -> Path:  # render()'s frames, Optional in type
    """Write RGB frames (each H x W x 3 uint8) as an animated GIF with matplotlib's Pillow writer, ``fps``
    frames a second; ValueError, before anything is written, for no frames or an ``fps`` that is not positive."""
    if not fps > 0:  # also NaN; the Pillow writer divides by it
        raise ValueError(f"save_gif: fps must be a positive number of frames per second, got {fps!r}")
    from matplotlib.animation import PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    stills = [np.asarray(f) for f in frames]
    if not stills:
        raise ValueError("save_gif needs at least one frame")
    height, width = stills[0].shape[:2]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure = Figure(figsize=(width / 100, height / 100), dpi=100)
    FigureCanvasAgg(figure)
    ax = figure.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.axis("off")
    image = ax.imshow(stills[0])
    writer = PillowWriter(fps=fps)
    with writer.saving(figure, str(path), dpi=100):
        for frame in stills:
            image.set_data(frame)
            writer.grab_frame()
    return path
