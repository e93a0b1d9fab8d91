"""Geometric safety checks: oriented-rectangle contact, bumper gaps and time to collision.

SUMO does not report side contact with a vehicle in the adjacent lane until the ego's front
bumper has crossed into that lane (measured on SUMO 1.28), so the product checks contact itself:
each vehicle is a rectangle (centre, heading, length, width) and two rectangles touch when no
separating axis exists (the separating-axis theorem on the four edge normals).
All functions broadcast over leading dimensions (steps, vehicles).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def lateral_half_extent(width: Any, length: Any, cos_rel: Any, sin_rel: Any) -> Any:
    """How far a body reaches to either side of its centre across a line [m]:
    ``0.5 (w |cos(rel)| + l |sin(rel)|)``, ``rel`` its heading relative to the line's.

    Takes the cosine and sine of ``rel`` so that a caller in the per-step path can use
    ``math`` on floats and a report ``numpy`` on arrays; both work here.
    """
    return 0.5 * (width * abs(cos_rel) + length * abs(sin_rel))


def rectangles_overlap(
    xy_a: ArrayLike, heading_a: ArrayLike, length_a: ArrayLike, width_a: ArrayLike,
    xy_b: ArrayLike, heading_b: ArrayLike, length_b: ArrayLike, width_b: ArrayLike,
    margin: float = 0.0,
) -> NDArray[np.bool_]:
    """Whether oriented rectangles A and B overlap (separating-axis test).

    Parameters
    ----------
    xy_a, xy_b : array of shape (..., 2)
        Rectangle centres [m].
    heading_a, heading_b : array of shape (...)
        Headings [rad] (the length runs along the heading).
    length_a, width_a, length_b, width_b : array of shape (...)
        Dimensions [m].
    margin : float
        Grows every half-dimension by this much [m] (0: physical contact).

    Returns
    -------
    overlap : bool array of shape (...)
    """
    xy_a = np.asarray(xy_a, dtype=float)
    xy_b = np.asarray(xy_b, dtype=float)
    delta = xy_b - xy_a
    ha = np.asarray(heading_a, dtype=float)
    hb = np.asarray(heading_b, dtype=float)
    half_a = (0.5 * np.asarray(length_a, dtype=float) + margin,
              0.5 * np.asarray(width_a, dtype=float) + margin)
    half_b = (0.5 * np.asarray(length_b, dtype=float) + margin,
              0.5 * np.asarray(width_b, dtype=float) + margin)
    ua = (np.cos(ha), np.sin(ha))
    va = (-ua[1], ua[0])
    ub = (np.cos(hb), np.sin(hb))
    vb = (-ub[1], ub[0])
    separated = np.zeros(np.broadcast(ha, hb, delta[..., 0]).shape, dtype=bool)
    for axis in (ua, va, ub, vb):
        dist = np.abs(delta[..., 0] * axis[0] + delta[..., 1] * axis[1])
        ra = (half_a[0] * np.abs(ua[0] * axis[0] + ua[1] * axis[1])
              + half_a[1] * np.abs(va[0] * axis[0] + va[1] * axis[1]))
        rb = (half_b[0] * np.abs(ub[0] * axis[0] + ub[1] * axis[1])
              + half_b[1] * np.abs(vb[0] * axis[0] + vb[1] * axis[1]))
        separated |= dist > ra + rb
    return ~separated


def contact_onsets(overlap: NDArray[np.bool_]) -> int:
    """Number of contact events in a (steps, vehicles) overlap record: rising edges per vehicle."""
    overlap = np.asarray(overlap, dtype=bool)
    if overlap.size == 0:
        return 0
    before = np.vstack([np.zeros((1,) + overlap.shape[1:], dtype=bool), overlap[:-1]])
    return int(np.count_nonzero(overlap & ~before))


def bumper_gap_and_ttc(
    ds: ArrayLike, dd: ArrayLike, closing_speed: ArrayLike,
    length_a: ArrayLike, width_a: ArrayLike, length_b: ArrayLike, width_b: ArrayLike,
) -> tuple[Array, Array]:
    """Longitudinal bumper-to-bumper gap and time to collision between A and vehicles B.

    Only pairs that share lateral space (``|dd|`` below the half-widths' sum) count; the others
    get ``inf``. ``ds`` is B's arc position minus A's along A's lane [m] (positive: B ahead),
    ``closing_speed`` the rate at which ``|ds|`` shrinks [m/s]. TTC is gap / closing speed for a
    closing pair with a positive gap, else ``inf``.
    """
    ds = np.asarray(ds, dtype=float)
    dd = np.asarray(dd, dtype=float)
    closing = np.asarray(closing_speed, dtype=float)
    lateral = np.abs(dd) < 0.5 * (np.asarray(width_a) + np.asarray(width_b))
    gap = np.abs(ds) - 0.5 * (np.asarray(length_a) + np.asarray(length_b))
    gap = np.where(lateral, gap, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(lateral & (closing > 1e-6) & (gap > 0.0), gap / closing, np.inf)
    return gap, ttc
