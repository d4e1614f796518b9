"""numpy for the chain's small arrays (tens to hundreds of elements), where the generic
machinery's own cost is most of the work: a median by sorting. (The loops over such arrays,
where even the raw calls cost more than the arithmetic, are compiled with numba where they
are used: the snakes, the Lloyd steps, the corners, the lip components.)"""

from __future__ import annotations

import numpy as np


def median(values: np.ndarray) -> np.ndarray:
    """The median along the first axis, by sorting: np.median's generic machinery costs
    more than the sort on a few values (a 0-d array for 1-D input)."""
    ordered = np.sort(values, axis=0)
    n = len(ordered)
    return 0.5 * (ordered[(n - 1) // 2] + ordered[n // 2])
