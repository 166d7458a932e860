"""Display-free ``rgb_array`` frames drawn with numpy: carriages coloured by deceleration, a
stroke gauge under every interface, a deceleration bar and a time bar."""

from __future__ import annotations

from typing import Any

import numpy as np

WIDTH, HEIGHT = 640, 200
#: Height of a full stroke gauge, px; a gauge draws up to ``GAUGE_CAP`` × the stroke.
GAUGE_PX, GAUGE_CAP = 40, 1.2


def gauge_fraction(deflection: float, stroke: float) -> float:
    """How much of an interface's stroke its gauge shows: compression over the stroke, above 1
    past the end stop. Only compression uses stroke: a coupler in tension and an open gap
    before contact (a contact's deflection is minus the gap) show an empty gauge; an unlimited
    stroke shows none."""
    if not np.isfinite(stroke) or stroke <= 0:
        return 0.0
    return max(float(deflection), 0.0) / float(stroke)


def decel_colour(a_g: float, full_g: float = 5.0) -> np.ndarray:
    """Green (0 g) through yellow to red (``full_g`` and beyond)."""
    t = float(np.clip(a_g / full_g, 0.0, 1.0))
    return np.array([min(1.0, 2 * t), min(1.0, 2 * (1 - t)), 0.1]) * 255


class Renderer:
    """Draws frames for one scenario; the time bar spans ``max_time`` (s), the episode's limit."""

    def __init__(self, scenario, max_time: float):
        self.scenario = scenario
        self.max_time = float(max_time)
        self.lengths = np.asarray(scenario.lengths)
        strokes = np.asarray(scenario.strokes)
        self.strokes = np.where(np.isfinite(strokes), strokes, np.nan)
        self.g = scenario.g
        self.span = float(self.lengths.sum()) * 1.25 + 10.0

    def frame(self, state: dict[str, Any], info: dict[str, Any]) -> np.ndarray:
        img = np.full((HEIGHT, WIDTH, 3), 245, dtype=np.uint8)
        img[128:131, :] = 90  # rail
        x = np.asarray(state["x"])
        centre = 0.5 * (x.min() + x.max())
        px_per_m = WIDTH / self.span

        def col(xm: float) -> int:
            return int(round((xm - centre) * px_per_m + WIDTH / 2))

        a = np.abs(np.asarray(state["a"])) / self.g
        for i, (xi, li) in enumerate(zip(x, self.lengths, strict=True)):
            x0, x1 = col(xi - 0.5 * li) + 1, col(xi + 0.5 * li) - 1
            x0, x1 = max(x0, 0), min(x1, WIDTH)
            if x1 > x0:
                img[80:126, x0:x1] = decel_colour(a[i])
                img[80:82, x0:x1] = 40
                img[124:126, x0:x1] = 40
            for w in (xi - 0.3 * li, xi + 0.3 * li):  # wheels
                c = col(w)
                if 3 <= c < WIDTH - 3:
                    img[126:132, c - 3:c + 3] = 30
        # Stroke gauges: one bar per interface, filled by compression / stroke, red past the stop.
        d = np.asarray(state["deflection"])
        for j, dj in enumerate(d):
            c = col(x[j] + 0.5 * self.lengths[j])
            frac = gauge_fraction(dj, self.strokes[j])
            h = int(min(frac, GAUGE_CAP) * GAUGE_PX)
            if 4 <= c < WIDTH - 4:
                img[140:182, c - 4:c + 4] = 210
                img[182 - h:182, c - 4:c + 4] = (200, 30, 30) if frac > 1.0 else (40, 90, 200)
        # Peak deceleration bar at the top, scaled to 10 g.
        peak = float(info.get("peak_decel_g", 0.0))
        w = int(min(peak / 10.0, 1.0) * (WIDTH - 20))
        img[15:30, 10:WIDTH - 10] = 220
        img[15:30, 10:10 + w] = decel_colour(peak)
        t = float(state.get("time", 0.0))
        tw = int(min(t / self.max_time, 1.0) * (WIDTH - 20))
        img[40:46, 10:10 + tw] = 120
        return img

