"""Plain numpy references used by the DTW tests."""

import numpy as np


def dtw_numpy(x, y, band=None):
    """Eq. 2.7 with L2 local cost, band as dtaidistance's window = band + 1."""
    n, m = len(x), len(y)
    D = np.linalg.norm(x[:, None] - y[None], axis=-1)
    p = np.full((n + 1, m + 1), np.inf)
    p[0, 0] = 0.0
    for i in range(n):
        for j in range(m):
            if band is not None:
                if i - j > max(0, n - m) + band or j - i > max(0, m - n) + band:
                    continue
            p[i + 1, j + 1] = D[i, j] + min(p[i, j + 1], p[i + 1, j], p[i, j])
    return p[n, m]


def is_valid_path(path, n, m):
    path = np.asarray(path)
    steps = np.diff(path, axis=0)
    return (
        tuple(path[0]) == (0, 0)
        and tuple(path[-1]) == (n - 1, m - 1)
        and bool(np.all(steps >= 0))
        and bool(np.all(steps <= 1))
        and bool(np.all(steps.sum(axis=1) >= 1))
    )
