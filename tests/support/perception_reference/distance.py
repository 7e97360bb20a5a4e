"""Signed distance of a pixel mask to its boundary, exact inside a narrow band (compiled with numba).

The mask-corruption model of :mod:`perception.sensing` needs the signed distance only where a boundary
can move, i.e. within a few pixels of it. :func:`band_signed_distance` computes it there bit for bit as
the full Euclidean distance transform would (``scipy.ndimage.distance_transform_edt``: the distance
between pixel centres, square root of an integer) and clips it to ``±(band - 0.5)`` elsewhere, at a
cost proportional to the boundary length instead of the image area.

Why it is exact: the nearest mask pixel of an outside pixel is always a mask pixel with a non-mask
4-neighbour (a step from an interior pixel toward the query pixel stays in the mask and gets closer),
and likewise inside; so splatting squared distances from the boundary pixels over a ``(2 band + 1)²``
window finds every distance up to ``band`` exactly, and proves every other one larger.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _band_d2(mask, band):
    """Squared distance to the other side within ``band`` px (Chebyshev window); larger: ``band² + 1``."""
    h, w = mask.shape
    far = band * band + 1
    d2 = np.full((h, w), far, np.int64)
    for r in range(h):
        for c in range(w):
            m = mask[r, c]
            edge = False
            if r > 0 and mask[r - 1, c] != m:
                edge = True
            elif r < h - 1 and mask[r + 1, c] != m:
                edge = True
            elif c > 0 and mask[r, c - 1] != m:
                edge = True
            elif c < w - 1 and mask[r, c + 1] != m:
                edge = True
            if not edge:
                continue
            # a boundary pixel on one side is a nearest candidate for the pixels of the other side
            for rr in range(max(0, r - band), min(h, r + band + 1)):
                dr = rr - r
                for cc in range(max(0, c - band), min(w, c + band + 1)):
                    if mask[rr, cc] == m:
                        continue
                    dc = cc - c
                    q = dr * dr + dc * dc
                    if q < d2[rr, cc]:
                        d2[rr, cc] = q
    return d2


def band_signed_distance(mask: np.ndarray, band: int) -> np.ndarray:
    """Signed distance (px) of pixel centres to the boundary of ``mask``, clipped to ``±(band - 0.5)``.

    < 0 inside (≤ -0.5), > 0 outside, as in :func:`perception.sensing.signed_distance`; values whose
    magnitude is at most ``band - 0.5`` are identical to it, the others are clipped (the mask must
    have pixels on both sides).
    """
    if band < 1:
        raise ValueError(f"band={band!r} must be >= 1 px")
    m = np.ascontiguousarray(mask, dtype=np.bool_)
    d2 = _band_d2(m, int(band))
    d = np.sqrt(np.minimum(d2, band * band).astype(np.float64)) - 0.5
    return np.where(m, -d, d)
