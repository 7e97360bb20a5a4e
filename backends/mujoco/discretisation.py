"""Where the rod's vertices sit so a vertex-based discrete rod clamps where the continuum rod does.

A discrete elastic rod bends at its vertices, each owning half of its two edges; a rod held on a pinned
edge therefore starts to bend half an edge before the edge's last vertex. Centring the last pinned edge
on the clamp (or grasp-band) end makes the free length exactly the continuum one, still with the same
number of elements (measured: -7.3 % tip-deflection error without this at 20 elements, -0.07 % with it).
"""

from __future__ import annotations

import numpy as np

from rodforesight.core.errors import UserError


def clamped_arc_lengths(
    length: float, elements: int, band: tuple[float, float]
) -> tuple[np.ndarray, list[int]]:
    """Vertex arc lengths and the pinned vertex ids for a rod held on ``band`` = [s0, s1].

    Layout: ``p`` elements over [0, s0], one over [s0, s1 - h/2], the pinned edge [s1 - h/2, s1 + h/2]
    and ``m`` equal free elements of length h over [s1 + h/2, length].
    """
    s0, s1 = float(band[0]), float(band[1])
    if not (0.0 <= s0 < s1 < length):
        raise UserError(f"band={band!r} must satisfy 0 <= s0 < s1 < length={length}")
    nominal = length / elements
    p = int(round(s0 / nominal)) if s0 > 0 else 0
    if s0 > 0:
        p = max(p, 1)
    m = elements - 2 - p
    if m < 1:
        raise UserError(f"elements={elements} too few for a band at {band!r}")
    h = (length - s1) / (m + 0.5)
    if s1 - h / 2 <= s0 + 1e-9:
        raise UserError(
            f"band {band!r} is shorter than half a free element ({h / 2:.3g}); use more elements"
        )
    s = list(np.linspace(0.0, s0, p + 1)) if p > 0 else [0.0]
    s += [s1 - h / 2, s1 + h / 2] + [s1 + h / 2 + j * h for j in range(1, m + 1)]
    s = np.asarray(s)
    s[-1] = length
    pinned = [i for i, v in enumerate(s) if s0 - 1e-9 <= v <= s1 + h / 2 + 1e-9]
    return s, pinned
