"""Statistics of batch reports: the Wilson score interval of a rate."""

from __future__ import annotations

import math

#: Two-sided 95 % normal quantile.
Z95 = 1.959963984540054


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k / n.

    Returns (nan, nan) for n = 0. ``z`` is the normal quantile (default 95 % two-sided).
    ValueError unless 0 <= k <= n.
    """
    if n < 0 or not 0 <= k <= max(n, 0):
        raise ValueError(f"k must be in [0, n] and n >= 0, got k={k!r}, n={n!r}")
    if n == 0:
        return math.nan, math.nan
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)
