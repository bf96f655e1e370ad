"""The action check every env shares: real numbers only."""

from __future__ import annotations

import numpy as np


def real_array(action, who: str) -> np.ndarray:
    """``action`` as a float64 array. Complex, string, boolean and object values raise
    ``ValueError`` (a float conversion would drop an imaginary part or parse "0.5")."""
    array = np.asarray(action)
    if array.dtype.kind not in "iuf":
        raise ValueError(f"{who}: actions must be real numbers (integer or float), got dtype {array.dtype}: "
                         f"{repr(action)[:80]}")
    return array.astype(np.float64, copy=False)
