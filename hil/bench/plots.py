"""Drawing pieces the bench's plots share: the ship outline of the run report's track chart
(`hil.bench.report`) and of `hil maneuver turning --plot` (`hil.bench.commands.maneuver`), and the
fixed figure margins of the report's charts, one copy each."""

from __future__ import annotations

import math

import numpy as np


def ship_outline(north: float, east: float, heading_rad: float, lpp: float, beam: float):
    """A to-scale hull outline about the midship point (pointed bow, parallel body, square stern),
    at the heading: -> (east[], north[]), closed (the last point is the bow again)."""
    half = beam / 2.0
    body_x = np.array([0.5, 0.3, -0.5, -0.5, 0.3, 0.5]) * lpp
    body_y = np.array([0.0, half, half, -half, -half, 0.0])
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    n = north + body_x * c - body_y * s
    e = east + body_x * s + body_y * c
    return e, n


def fixed_margins(fig, left: float, right: float, bottom: float, top: float, hspace: float | None = None) -> None:
    """The subplots' margins in inches from the figure's edges (`hspace`: the gap between stacked
    axes, a fraction of their height). In place of `tight_layout`, which measures every text by
    drawing the figure once more, and whose layout engine then makes `savefig` draw it twice; the
    margins hold tick labels of up to seven characters and an axis label beside them."""
    width, height = fig.get_size_inches()
    fig.subplots_adjust(left=left / width, right=1.0 - right / width, bottom=bottom / height,
                        top=1.0 - top / height, hspace=hspace)
