"""Peak bending strain of a discrete centreline, to flag states an elastic-only model should not trust.

Neither MuJoCo nor Exudyn models plasticity here; a step whose peak surface strain κ·r exceeds the
material's yield strain is reported (``StepInfo.extras['beyond_yield']``) rather than silently trusted.
"""

from __future__ import annotations

import numpy as np


def peak_bending_strain(points_mm: np.ndarray, radius_mm: float) -> float:
    """max κ·r over interior vertices; κ from the turning angle over the Voronoi length."""
    e = np.diff(np.asarray(points_mm, dtype=float), axis=0)
    ln = np.linalg.norm(e, axis=1)
    t = e / ln[:, None]
    cos = np.clip(np.sum(t[1:] * t[:-1], axis=1), -1.0, 1.0)
    kappa = np.arccos(cos) / (0.5 * (ln[1:] + ln[:-1]))
    return float(kappa.max() * radius_mm) if len(kappa) else 0.0
