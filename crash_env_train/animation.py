"""Annotated GIFs of episodes: each ``rgb_array`` frame of the env with the time, the trains'
speeds, the current and peak deceleration and a legend drawn under it (matplotlib), written
with Pillow so that no frame is dropped and every frame keeps its duration."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

#: What the env's frame shows (crash_env.render).
LEGEND = (
    ("#19e619", "carriage: deceleration 0 g (green) to 5 g and more (red)"),
    ("#2a5ac8", "gauge under each interface: compression / stroke (empty: open gap; red: past the end stop)"),
    ("#dcdc00", "top bar: running peak deceleration (full width 10 g)"),
    ("#787878", "thin bar: time (full width: the episode's time limit)"),
)


class FrameAnnotator:
    """Draws the env's frame with a text panel under it; one figure reused for every frame."""

    def __init__(self, scenario, frame_shape: tuple[int, ...]):
        from matplotlib.patches import Patch

        from crash_env.plotting import pyplot

        self.plt = pyplot()
        self.g = scenario.g
        self.train_of = np.asarray(scenario.train_of)
        self.masses = np.asarray(scenario.masses, dtype=float)
        h, w = frame_shape[:2]
        panel = 110
        dpi = 100
        self.fig = self.plt.figure(figsize=(w / dpi, (h + panel) / dpi), dpi=dpi)
        self.ax = self.fig.add_axes((0, panel / (h + panel), 1, h / (h + panel)))
        self.ax.set_axis_off()
        self.im = self.ax.imshow(np.zeros((h, w, 3), dtype=np.uint8), interpolation="nearest")
        self.text = self.fig.text(0.01, (panel - 6) / (h + panel), "", va="top", ha="left", fontsize=8.5,
                                  family="monospace")
        self.fig.legend(handles=[Patch(color=c, label=t) for c, t in LEGEND], loc="lower right", fontsize=6.5,
                        frameon=False, bbox_to_anchor=(1.0, 0.0), handlelength=1.2)

    def speeds_kmh(self, v: np.ndarray) -> list[float]:
        """Mass-weighted mean speed of every train, km/h."""
        return [float(np.average(v[self.train_of == t], weights=self.masses[self.train_of == t]) * 3.6)
                for t in range(int(self.train_of.max()) + 1)]

    def __call__(self, frame: np.ndarray, state: dict[str, Any], info: dict[str, Any], label: str = "") -> np.ndarray:
        v = np.asarray(state["v"], dtype=float)
        a = float(np.max(np.abs(np.asarray(state["a"], dtype=float)))) / self.g
        speeds = ", ".join(f"train {t}: {s:5.1f}" for t, s in enumerate(self.speeds_kmh(v)))
        self.im.set_data(frame)
        self.text.set_text(
            (f"{label}\n" if label else "")
            + f"t = {float(state['time']):5.2f} s   speed (km/h) {speeds}\n"
            + f"deceleration now {a:5.2f} g   peak {float(info.get('peak_decel_g', 0.0)):5.2f} g"
        )
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        self.plt.close(self.fig)


def check_gif_path(path: str | os.PathLike) -> None:
    """Refuse, before any work, a GIF path that cannot be written: a ``ValueError`` naming it."""
    p = os.fspath(path)
    if os.path.splitext(p)[1].lower() != ".gif":
        raise ValueError(f"--gif {p!r}: the file must end in .gif")
    parent = os.path.dirname(os.path.abspath(p))
    if not os.path.isdir(parent):
        raise ValueError(f"--gif {p!r}: folder {parent!r} does not exist")
    if os.path.isdir(p) or not os.access(parent, os.W_OK) or (os.path.exists(p) and not os.access(p, os.W_OK)):
        raise ValueError(f"--gif {p!r}: cannot write there")


def write_gif(path: str | os.PathLike, frames: list[np.ndarray], durations_ms: list[int]) -> dict[str, Any]:
    """Write ``frames`` with per-frame durations (milliseconds; GIF stores hundredths of a
    second), looping, and read the file back: returns ``frames`` (the count in the file),
    ``durations_ms`` and ``total_ms`` as written."""
    from PIL import Image, ImageSequence

    if len(frames) != len(durations_ms) or not frames:
        raise ValueError("one duration per frame, at least one frame")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    # Pillow merges a frame identical to the one before into it (adding the durations); frames
    # here carry the time, so none are identical, and the read-back count says what was written.
    images[0].save(path, save_all=True, append_images=images[1:], duration=[int(d) for d in durations_ms],
                   loop=0, optimize=False, disposal=1)
    with Image.open(path) as im:
        written = [int(frame.info.get("duration", 0)) for frame in ImageSequence.Iterator(im)]
    return {"frames": len(written), "durations_ms": written, "total_ms": int(sum(written))}
