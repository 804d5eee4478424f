"""The one check of pinhole intrinsics K (3x3, pixels; docs/frame-format.md).

numpy only and apart from `optigeo.geometry`: the planners and the frame reader, which
every `optigeo` call loads, use it without paying for scipy.optimize (~0.4 s).
"""

from __future__ import annotations

import numpy as np


def check_intrinsics(K, where: str) -> np.ndarray:
    """K as a (3, 3) float64 array with finite entries and focals fx, fy > 0.

    Raises:
        ValueError: naming `where` (the caller or the file), the problem and the value.
    """
    try:
        K = np.asarray(K, dtype=np.float64)
    except ValueError as exc:  # ragged rows or text
        raise ValueError(f"{where}: K must be a 3x3 array of numbers ({exc})") from None
    if K.shape != (3, 3):
        raise ValueError(f"{where}: K must be 3x3, got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise ValueError(f"{where}: K has non-finite values {K.tolist()}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"{where}: K focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
    return K
