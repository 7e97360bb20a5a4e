"""Signed distance of a pixel mask to its boundary, exact inside a narrow band (compiled with numba).

The mask-corruption model of :mod:`perception.sensing` needs the signed distance only where a boundary
can move, i.e. within a few pixels of it. :func:`band_signed_distance` computes it there bit for bit as
the full Euclidean distance transform would (``scipy.ndimage.distance_transform_edt``: the distance
between pixel centres, square root of an integer) and clips it to ``±(band - 0.5)`` elsewhere, at a
cost proportional to the area of the mask's bounding box grown by the band instead of the image area.

Algorithm: the exact squared Euclidean distance transform of Meijster, Roerdink & Hesselink ("A general
algorithm for computing distance transforms in linear time", Mathematical Morphology and its
Applications to Image and Signal Processing, 2000): a column pass (distance to the nearest feature in
the column) and a row pass (lower envelope of parabolas), integer arithmetic throughout, once with
the mask as the features (distances of the outside pixels) and once with its complement (inside).

Why a window suffices: with ``W`` the mask's bounding box grown by ``band + 1`` px (cut at the image
border), every outside pixel of ``W`` finds its nearest mask pixel inside ``W`` (all mask pixels are),
and every inside pixel finds its nearest outside pixel inside ``W``: an outside pixel beyond ``W`` is
never closer than its projection onto the ring just around the bounding box, which is outside the mask
and inside ``W``. Pixels beyond ``W`` are farther than ``band`` from the mask: they get ``band - 0.5``.
"""

from __future__ import annotations

import numba
import numpy as np

from rodforesight.core.errors import UserError

_INF = 1 << 20  # "no feature in this column": larger than any image side


@numba.njit(cache=True, inline="always")
def _sep(i, u, gi, gu):
    """Meijster's Sep: the last x at which the parabola at ``i`` is not above the one at ``u`` (i < u)."""
    return (u * u - i * i + gu - gi) // (2 * (u - i))


@numba.njit(cache=True)
def _edt_rows(g, out, s, t):
    """Row pass: ``out[r, x] = min_i (x - i)² + g[r, i]²`` (exact, integers), per row of ``g``."""
    rows, m = g.shape
    for r in range(rows):
        q = 0
        s[0] = 0
        t[0] = 0
        for u in range(1, m):
            gu = g[r, u] * g[r, u]
            while q >= 0:
                sq = s[q]
                a = t[q] - sq
                b = t[q] - u
                if a * a + g[r, sq] * g[r, sq] > b * b + gu:
                    q -= 1
                else:
                    break
            if q < 0:
                q = 0
                s[0] = u
            else:
                sq = s[q]
                w = 1 + _sep(sq, u, g[r, sq] * g[r, sq], gu)
                if w < m:
                    q += 1
                    s[q] = u
                    t[q] = w
        for u in range(m - 1, -1, -1):
            sq = s[q]
            d = u - sq
            out[r, u] = d * d + g[r, sq] * g[r, sq]
            if u == t[q]:
                q -= 1


@numba.njit(cache=True)
def window_d2(mask, r0, r1, c0, c1):
    """Squared distance of every pixel of the window ``[r0, r1) x [c0, c1)`` of ``mask`` to the nearest
    window pixel of the other value (int64; ``≥ 2²⁰`` where the window has none)."""
    h = r1 - r0
    w = c1 - c0
    g_in = np.empty((h, w), np.int64)  # column distance to the nearest outside pixel
    g_out = np.empty((h, w), np.int64)  # column distance to the nearest mask pixel
    for c in range(w):
        a = _INF
        b = _INF
        for r in range(h):
            if mask[r0 + r, c0 + c]:
                b = 0
                a = a + 1 if a < _INF else _INF
            else:
                a = 0
                b = b + 1 if b < _INF else _INF
            g_in[r, c] = a
            g_out[r, c] = b
        for r in range(h - 2, -1, -1):
            if g_in[r + 1, c] + 1 < g_in[r, c]:
                g_in[r, c] = g_in[r + 1, c] + 1
            if g_out[r + 1, c] + 1 < g_out[r, c]:
                g_out[r, c] = g_out[r + 1, c] + 1
    s = np.empty(w, np.int64)
    t = np.empty(w, np.int64)
    d_in = np.empty((h, w), np.int64)
    d_out = np.empty((h, w), np.int64)
    _edt_rows(g_in, d_in, s, t)
    _edt_rows(g_out, d_out, s, t)
    for r in range(h):
        for c in range(w):
            if mask[r0 + r, c0 + c]:
                d_out[r, c] = d_in[r, c]
    return d_out


@numba.njit(cache=True)
def window_sdf(mask, r0, r1, c0, c1):
    """Exact signed distance (px, < 0 inside) of the window ``[r0, r1) x [c0, c1)`` of ``mask``, for a
    window holding the mask's bounding box grown by at least 1 px (cut at the image border)."""
    d2 = window_d2(mask, r0, r1, c0, c1)
    out = np.empty(d2.shape)
    for r in range(r1 - r0):
        for c in range(c1 - c0):
            d = np.sqrt(np.float64(d2[r, c])) - 0.5
            out[r, c] = -d if mask[r0 + r, c0 + c] else d
    return out


@numba.njit(cache=True)
def window_band_sdf(mask, r0, r1, c0, c1, band, out):
    """Band-clipped signed distance on a window (see the module docstring), written into ``out``."""
    d2 = window_d2(mask, r0, r1, c0, c1)
    b2 = band * band
    for r in range(r1 - r0):
        for c in range(c1 - c0):
            q = d2[r, c]
            d = np.sqrt(np.float64(q if q < b2 else b2)) - 0.5
            out[r, c] = -d if mask[r0 + r, c0 + c] else d


@numba.njit(cache=True)
def _band_sdf(mask, band):
    h, w = mask.shape
    out = np.full((h, w), band - 0.5)
    rmin, rmax, cmin, cmax = h, -1, w, -1
    for r in range(h):
        for c in range(w):
            if mask[r, c]:
                rmin = min(rmin, r)
                rmax = max(rmax, r)
                cmin = min(cmin, c)
                cmax = max(cmax, c)
    r0, r1 = max(0, rmin - band - 1), min(h, rmax + band + 2)
    c0, c1 = max(0, cmin - band - 1), min(w, cmax + band + 2)
    window_band_sdf(mask, r0, r1, c0, c1, band, out[r0:r1, c0:c1])
    return out


def band_signed_distance(mask: np.ndarray, band: int) -> np.ndarray:
    """Signed distance (px) of pixel centres to the boundary of ``mask``, clipped to ``±(band - 0.5)``.

    < 0 inside (≤ -0.5), > 0 outside, as in :func:`perception.sensing.signed_distance`; values whose
    magnitude is at most ``band - 0.5`` are identical to it, the others are clipped (the mask must
    have pixels on both sides).
    """
    if band < 1:
        raise UserError(f"band={band!r} must be >= 1 px")
    return _band_sdf(np.ascontiguousarray(mask, dtype=np.bool_), int(band))
