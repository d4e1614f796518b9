"""numpy for the chain's small arrays (tens to hundreds of elements), where the generic
wrappers' own cost is most of the work: the raw ufuncs, and a median by sorting. (The loops
over such arrays, where even the raw calls cost more than the arithmetic, are compiled with
numba where they are used: the snakes, the Lloyd steps, the corners, the lip components.)"""

from __future__ import annotations

import numpy as np

#: np.interp without its wrapper (which only picks the complex or the real version).
interp = np.core.multiarray.interp
#: np.clip's ufunc, without the wrapper's argument handling.
clip = np.core.umath.clip


def median(values: np.ndarray) -> np.ndarray:
    """The median along the first axis, by sorting: np.median's generic machinery costs
    more than the sort on a few values (a 0-d array for 1-D input)."""
    ordered = np.sort(values, axis=0)
    n = len(ordered)
    return 0.5 * (ordered[(n - 1) // 2] + ordered[n // 2])
