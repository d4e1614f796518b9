"""numpy for the chain's small arrays (tens to hundreds of elements), where the generic
machinery's own cost is most of the work: a median by sorting; and small symmetric positive
definite systems (a cubic's 4 x 4 normal equations, the loop's 8 x 8 ones) solved by
Cholesky, as kernels (compiled with the loops that call them). (The loops over such arrays,
where even the raw calls cost more than the arithmetic, are compiled with numba where they
are used: the snakes, the Lloyd steps, the corners, the lip components.)"""

from __future__ import annotations

import numpy as np

from .kernels import kernel


def median(values: np.ndarray) -> np.ndarray:
    """The median along the first axis, by sorting: np.median's generic machinery costs
    more than the sort on a few values (a 0-d array for 1-D input)."""
    ordered = np.sort(values, axis=0)
    n = len(ordered)
    return 0.5 * (ordered[(n - 1) // 2] + ordered[n // 2])


@kernel
def cholesky(a):
    """The lower triangular L (n, n) with L L^T = ``a``, a symmetric positive definite (n, n)
    (a pivot that rounding leaves at or below zero is taken as 1e-12)."""
    n = a.shape[0]
    lower = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = a[i, j]
            for k in range(j):
                s -= lower[i, k] * lower[j, k]
            lower[i, j] = np.sqrt(max(s, 1e-12)) if i == j else s / lower[j, j]
    return lower


@kernel
def cholesky_solve(lower, b):
    """x (n,) with L L^T x = ``b`` (n,), for L = cholesky(a): forward, then back substitution."""
    n = b.shape[0]
    y = np.empty(n)
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= lower[i, k] * y[k]
        y[i] = s / lower[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= lower[k, i] * x[k]
        x[i] = s / lower[i, i]
    return x
