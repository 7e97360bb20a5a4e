"""Union-find for the compiled connected-component passes of the segmenter and the estimator."""

from __future__ import annotations

import numba


@numba.njit(cache=True)
def find_root(parent, i):
    """Root of element ``i`` in the forest ``parent``, halving the path on the way (amortised O(α))."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i
