"""``np.median`` and ``np.unique`` of indices without their ``np.ma`` checks, which import
numpy.ma on a process's first call (~15 ms of a ``cltex render``, on its critical path:
the meshes' bounds, the environment's sun extraction, the shadow fit)."""

from __future__ import annotations

import numpy as np

__all__ = ["median", "distinct"]


def median(values) -> float:
    """The median of ``values`` (any shape, flattened), as ``np.median`` gives it for finite
    values (the mean of the two middle ones for an even count, in the array's dtype); NaN
    if any value is NaN (np.median's rule); ValueError when empty."""
    a = np.asarray(values).reshape(-1)
    n = a.size
    if n == 0:
        raise ValueError("median of no values")
    if a.dtype.kind == "f" and np.isnan(a).any():
        return float("nan")
    k = n // 2
    if n % 2:
        return float(np.partition(a, k)[k])
    part = np.partition(a, [k - 1, k])
    return float(np.mean(part[k - 1:k + 1]))


def distinct(idx, count: int) -> np.ndarray:
    """``np.unique`` of integer indices in [0, ``count``) (any shape, flattened): sorted, each
    once."""
    seen = np.zeros(int(count), bool)
    seen[np.ravel(idx)] = True
    return np.flatnonzero(seen)
