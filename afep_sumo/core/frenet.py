"""The Frenet frame of a reference path (paper eqs. 3-8).

A :class:`ReferencePath` turns the paper's waypoints ``P_ref`` (eq. 4) into a smooth curve
``p(s)`` parameterised by arc length ``s`` [m] and provides the map ``T`` of eq. 3 and its
inverse:

- eq. 5, global -> Frenet: :meth:`ReferencePath.to_frenet` (foot point of the nearest point of
  the path, ``d`` signed, positive to the left of the direction of travel);
- eq. 6, dynamic state global -> Frenet: :meth:`ReferencePath.global_to_frenet_state`;
- eq. 7, Frenet -> global position and heading: :meth:`ReferencePath.to_global` and
  :meth:`ReferencePath.frenet_heading_to_global`;
- eq. 8, velocity (and acceleration) Frenet -> global:
  :meth:`ReferencePath.frenet_to_global_state`.

The state transforms are the exact kinematics of ``r = p(s) + d n(s)`` (with ``t' = kappa n``,
``n' = -kappa t``)::

    r_dot  = (1 - kappa d) s_dot t + d_dot n
    r_ddot = [(1 - kappa d) s_ddot - kappa' d s_dot^2 - 2 kappa s_dot d_dot] t
           + [d_ddot + kappa (1 - kappa d) s_dot^2] n

so the two directions are inverses of each other. The paper's eq. 6 is an approximation of the
same relations (see ``docs/paper_mapping.md``, "Frenet frame"). Everything is valid inside the band
``1 - kappa d > 0`` (closer to the path than its centre of curvature).

Conventions: lengths [m], angles [rad] counter-clockwise from +x, curvature [1/m] positive for a
left turn. On a closed path ``s`` wraps modulo :attr:`ReferencePath.length`; an open path is
continued beyond both ends by straight lines along the end tangents (curvature 0 there).
Internally points and vectors are complex numbers ``x + iy`` (half the numpy calls).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline, splev, splprep
from scipy.spatial import cKDTree

__all__ = ["ReferencePath", "unwrap_s"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

# 5-point Gauss-Legendre rule on [0, 1] for the arc-length integral of |r'(u)|.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W

# Largest look-up grid stored as a dense table (8 bytes a cell); larger ones are searched.
_DENSE_GRID_MAX_CELLS = 2_000_000


def _is_positive_number(val: object) -> bool:
    return bool(isinstance(val, (int, float, np.floating, np.integer))
                and not isinstance(val, bool) and math.isfinite(val) and val > 0)


def unwrap_s(s: ArrayLike, s_ref: ArrayLike, length: float) -> FloatArray:
    """Shift arc lengths by whole laps into ``(s_ref - length/2, s_ref + length/2]``.

    Used on a closed path so that a neighbour ahead of ``s_ref`` gets a larger ``s`` and one
    behind a smaller ``s``, also across the seam at ``s = 0``.

    Parameters
    ----------
    s : float or ndarray of shape (M,)
        Arc lengths [m].
    s_ref : float or ndarray broadcastable with ``s``
        Reference arc length(s) [m].
    length : float
        Lap length [m], > 0.

    Returns
    -------
    ndarray
        ``s + k * length`` with integer ``k``, the broadcast shape of ``s`` and ``s_ref`` [m].
    """
    if not _is_positive_number(length):
        raise ValueError(f"length must be a finite number > 0, got {length!r}")
    s_arr = np.asarray(s, dtype=float)
    x = s_arr - np.asarray(s_ref, dtype=float)
    return s_arr - length * np.ceil((x - 0.5 * length) / length)


def _as_s(s: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(s, dtype=float)
    if arr.ndim == 0:
        return arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a scalar or a 1-D array, got shape {arr.shape}")
    return arr


def _as_z(xy: ArrayLike, name: str) -> ComplexArray:
    """(M, 2) or (2,) real -> (M,) complex x + iy (a view when possible)."""
    arr = np.asarray(xy, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr.reshape(1, 2)
    elif arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (M, 2) or (2,), got {arr.shape}")
    return np.ascontiguousarray(arr).view(np.complex128).reshape(-1)


def _xy(z: ComplexArray) -> FloatArray:
    """(M,) complex -> (M, 2) real."""
    return np.ascontiguousarray(z).view(np.float64).reshape(-1, 2)


def _smoothing_spline(u: FloatArray, knots: FloatArray, closed: bool, smoothing: float):
    """A smoothing cubic spline r(u) through noisy points and its derivative, as callables
    returning arrays of shape (..., 2) like CubicSpline's."""
    tck, _ = splprep([knots[:, 0], knots[:, 1]], u=u, k=3, s=knots.shape[0] * smoothing**2,
                     per=1 if closed else 0, quiet=2)
    period = float(u[-1] - u[0])

    def wrap(uu: ArrayLike) -> FloatArray:
        uu = np.asarray(uu, dtype=float)
        return (uu - u[0]) % period + u[0] if closed else uu

    def r(uu: ArrayLike) -> FloatArray:
        return np.stack(splev(wrap(uu), tck), axis=-1)

    def dr(uu: ArrayLike) -> FloatArray:
        return np.stack(splev(wrap(uu), tck, der=1), axis=-1)

    return r, dr


def _checked_points(points: ArrayLike, closed: bool, sample_spacing: float,
                    lookup_margin: float, smoothing: float) -> tuple[FloatArray, float]:
    """The waypoints, checked, without repeated consecutive points (nor a repeated closing
    point of a closed path); and the length tolerance [m]."""
    if not (isinstance(smoothing, (int, float)) and math.isfinite(smoothing)
            and smoothing >= 0.0):
        raise ValueError(f"smoothing must be a finite number >= 0, got {smoothing!r}")
    if not isinstance(closed, (bool, np.bool_)):
        raise ValueError(f"closed must be a bool, got {closed!r}")  # noqa: TRY004
    for name, val in (("sample_spacing", sample_spacing), ("lookup_margin", lookup_margin)):
        if not _is_positive_number(val):
            raise ValueError(f"{name} must be a finite number > 0, got {val!r}")
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {pts.shape}")
    if pts.shape[0] < 3:
        raise ValueError(f"points must hold at least 3 points, got {pts.shape[0]}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite (no NaN or inf)")
    tol = 1e-9 * (float(np.max(np.abs(pts))) + 1.0)
    chords = np.hypot(*np.diff(pts, axis=0).T)
    if float(np.sum(chords)) <= tol:
        raise ValueError("points describe a path of zero length")
    pts = pts[np.concatenate(([True], chords > tol))]  # drop repeated consecutive points
    if closed and np.hypot(*(pts[-1] - pts[0])) <= tol:
        pts = pts[:-1]
    if pts.shape[0] < 3:
        raise ValueError(f"points must hold at least 3 distinct points, got {pts.shape[0]}")
    return pts, tol


def _chord_spline(pts: FloatArray, closed: bool,
                  smoothing: float) -> tuple[FloatArray, FloatArray, Any, Any]:
    """The spline ``r(u)`` through the points by cumulative chord length ``u``:
    ``(u, chord lengths, r, dr/du)``."""
    knots = np.vstack([pts, pts[:1]]) if closed else pts
    seg = np.hypot(*np.diff(knots, axis=0).T)
    u = np.concatenate(([0.0], np.cumsum(seg)))
    if smoothing > 0.0:
        r_u, dr_u = _smoothing_spline(u, knots, closed, smoothing)
    else:
        r_u = CubicSpline(u, knots, axis=0, bc_type="periodic" if closed else "not-a-knot")
        dr_u = r_u.derivative()
    return u, seg, r_u, dr_u


def _speed(dr_u: Any, uu: FloatArray) -> FloatArray:
    return np.hypot(*np.moveaxis(dr_u(uu), -1, 0))


def _arc(dr_u: Any, ua: FloatArray, ub: FloatArray) -> FloatArray:
    """Arc length of r between ua and ub (5-point Gauss-Legendre)."""
    uq = ua[:, None] + (ub - ua)[:, None] * _GL_X[None, :]
    return (_speed(dr_u, uq) * _GL_W).sum(axis=1) * (ub - ua)


def _arc_lengths(u: FloatArray, seg: FloatArray, dr_u: Any,
                 spacing: float) -> tuple[FloatArray, FloatArray]:
    """``(u_dense, s(u_dense))``: arc length on sub-intervals of at most ``spacing``;
    ValueError for a spline with a cusp."""
    n_sub = np.maximum(2, np.ceil(seg / spacing).astype(int))
    u_dense = np.concatenate(
        [np.linspace(u[j], u[j + 1], n_sub[j], endpoint=False) for j in range(seg.size)]
        + [u[-1:]]
    )
    # A cusp (the spline stops and turns back) shows as a turn of more than 90 degrees
    # of its tangent between neighbouring samples (at most sample_spacing apart).
    tan_dense = dr_u(u_dense) @ np.array([1.0, 1j])
    turn = np.angle(tan_dense[1:] * tan_dense[:-1].conj())
    if float(np.abs(tan_dense).min()) <= 1e-9 or float(np.abs(turn).max()) > 0.5 * np.pi:
        raise ValueError("points give a spline with a cusp (it turns back on itself); "
                         "check their order or spread them out")
    s_dense = np.concatenate(([0.0], np.cumsum(_arc(dr_u, u_dense[:-1], u_dense[1:]))))
    return u_dense, s_dense


class ReferencePath:
    """A smooth reference path with arc-length parameterisation and its Frenet frame.

    Parameters
    ----------
    points : array_like of shape (N, 2)
        The waypoints ``P_ref`` of eq. 4 [m] in driving order, N >= 3 distinct points.
        For a closed path a repeated closing point (last == first) is dropped.
    closed : bool
        True for a loop (periodic splines, ``s`` wraps modulo :attr:`length`).
    sample_spacing : float
        Knot spacing of the arc-length spline and of the nearest-point samples [m].
    lookup_margin : float
        Half-width [m] of the band around the path covered by the look-up grid of
        :meth:`to_frenet`; farther points take a k-d tree search (slower, same answer).
    smoothing : float
        Expected RMS error of the points [m]. 0 interpolates them; a positive value fits a
        smoothing spline (FITPACK, residual sum of squares ``N * smoothing**2``) instead, which
        keeps the curvature of rounded coordinates (SUMO writes 1 mm) free of noise.

    Notes
    -----
    Construction: a cubic spline ``r(u)`` through the points parameterised by cumulative chord
    length ``u`` (periodic if closed, not-a-knot otherwise); its arc length ``s(u)`` by
    5-point Gauss-Legendre on sub-intervals of at most ``sample_spacing``; ``u`` at equally
    spaced ``s_k`` (spline inverse plus one Newton correction); then a second cubic spline
    ``p(s)`` through ``(s_k, r(u(s_k)))`` (periodic, or clamped to the unit end tangents), so
    ``|p'(s)| = 1`` up to interpolation error. A spline with a cusp raises ValueError.
    """

    __slots__ = (
        "_below_length",
        "_clip",
        "_closed",
        "_g_cell",
        "_g_centre",
        "_g_grad",
        "_g_inv",
        "_g_keys",
        "_g_ny",
        "_g_table",
        "_g_origin",
        "_g_s",
        "_h",
        "_inv_h",
        "_length",
        "_n_int",
        "_samp_s",
        "_t0",
        "_t1",
        "_tab",
        "_tab_py",
        "_tree",
        "_z0",
        "_z1",
    )

    def __init__(
        self,
        points: ArrayLike,
        closed: bool = False,
        *,
        sample_spacing: float = 0.25,
        lookup_margin: float = 10.0,
        smoothing: float = 0.0,
    ) -> None:
        pts, tol = _checked_points(points, closed, sample_spacing, lookup_margin, smoothing)
        self._closed = bool(closed)
        spacing = float(sample_spacing)
        # 1. Chord-length spline r(u).
        u, seg, r_u, dr_u = _chord_spline(pts, closed, smoothing)
        # 2. Arc length s(u) on a dense u grid.
        u_dense, s_dense = _arc_lengths(u, seg, dr_u, spacing)
        length = float(s_dense[-1])
        if not length > tol:
            raise ValueError("points describe a path of zero length")
        self._length = length
        self._below_length = float(np.nextafter(length, 0.0))
        # 3. u at equally spaced s_k: spline inverse, then one Newton correction.
        n_int = max(8, math.ceil(length / spacing))
        s_k = np.linspace(0.0, length, n_int + 1)
        u_k = CubicSpline(s_dense, u_dense)(s_k)
        j = np.clip(np.searchsorted(u_dense, u_k, side="right") - 1, 0, u_dense.size - 2)
        u_k = u_k - (s_dense[j] + _arc(dr_u, u_dense[j], u_k) - s_k) / _speed(dr_u, u_k)
        u_k[0], u_k[-1] = u[0], u[-1]
        z_k = r_u(u_k)
        # 4. Arc-length spline p(s), and the nearest-point samples.
        self._set_arc_spline(s_k, z_k, u, dr_u)
        self._set_samples(s_k, z_k)
        self._build_grid(spacing, float(lookup_margin))

    def _set_arc_spline(self, s_k: FloatArray, z_k: FloatArray, u: FloatArray,
                        dr_u: Any) -> None:
        """The cubic ``p(s)`` through ``(s_k, z_k)``, its coefficients as complex numbers."""
        length = self._length
        n_int = s_k.size - 1
        if self._closed:
            z_k[-1] = z_k[0]
            p_s = CubicSpline(s_k, z_k, axis=0, bc_type="periodic")
        else:
            ta = dr_u(u[0]) / _speed(dr_u, u[:1])[0]
            tb = dr_u(u[-1]) / _speed(dr_u, u[-1:])[0]
            p_s = CubicSpline(s_k, z_k, axis=0, bc_type=((1, ta), (1, tb)))
        c = p_s.c[..., 0] + 1j * p_s.c[..., 1]  # (4, n_int): c[0] t^3 + c[1] t^2 + c[2] t + c[3]
        self._tab = np.ascontiguousarray(
            np.stack([c[0], c[1], c[2], c[3], 3.0 * c[0], 2.0 * c[1], 6.0 * c[0]])
        )
        self._tab_py = [tuple(complex(v) for v in col) for col in self._tab.T]
        self._n_int = n_int
        self._h = length / n_int
        self._inv_h = n_int / length
        self._clip = max(1.0, 8.0 * self._h)

    def _set_samples(self, s_k: FloatArray, z_k: FloatArray) -> None:
        """Nearest-point samples (the knots) and the ends of an open path."""
        n_samp = self._n_int if self._closed else self._n_int + 1
        self._samp_s = s_k[:n_samp].copy()
        self._tree = cKDTree(z_k[:n_samp])
        ends = self._local(np.array([0.0, self._length]), 1)
        self._z0, self._z1 = complex(ends[0][0]), complex(ends[0][1])
        self._t0 = complex(ends[1][0] / abs(ends[1][0]))
        self._t1 = complex(ends[1][1] / abs(ends[1][1]))

    @classmethod
    def circle(
        cls,
        radius: float,
        n_points: int = 360,
        start_angle: float = 0.0,
        *,
        sample_spacing: float = 0.25,
        lookup_margin: float = 10.0,
    ) -> ReferencePath:
        """A closed counter-clockwise circle centred at the origin.

        Parameters
        ----------
        radius : float
            Radius [m], > 0.
        n_points : int
            Number of polyline points (>= 3), equally spaced in polar angle.
        start_angle : float
            Polar angle [rad] of the point ``s = 0``.
        sample_spacing, lookup_margin : float
            As for the constructor [m].
        """
        if not _is_positive_number(radius):
            raise ValueError(f"radius must be a finite number > 0, got {radius!r}")
        if not isinstance(n_points, (int, np.integer)) or isinstance(n_points, bool) \
                or n_points < 3:
            raise ValueError(f"n_points must be an integer >= 3, got {n_points!r}")
        if not (isinstance(start_angle, (int, float, np.floating, np.integer))
                and math.isfinite(start_angle)):
            raise ValueError(f"start_angle must be a finite number, got {start_angle!r}")
        a = start_angle + 2.0 * np.pi * np.arange(n_points) / n_points
        return cls(np.column_stack([radius * np.cos(a), radius * np.sin(a)]), closed=True,
                   sample_spacing=sample_spacing, lookup_margin=lookup_margin)

    def _build_grid(self, spacing: float, margin: float) -> None:
        """Sparse grid over the band within ``margin`` of the path.

        Each stored cell keeps its centre c, the foot point s_c of c and the gradient
        ds/dr = t / (1 - kappa d_c) there (as the conjugate complex number), so a query point
        q in the cell gets s ~ s_c + Re(grad * (q - c)), a few mm off, in O(1).
        """
        cell = 2.0 * spacing
        # Raster the band: points at lateral offsets |d| <= margin + cell (cell / 2 apart) on
        # the normals at the knots, and on the straight continuations of an open path.
        s_r = self._samp_s
        if not self._closed:
            ext = np.arange(self._h, margin + cell, self._h)
            s_r = np.concatenate([-ext[::-1], s_r, self._length + ext])
        z_r, dz_r = self._local(s_r, 1)
        off = np.arange(-(margin + cell), margin + 1.25 * cell, 0.5 * cell)
        pts = (z_r[:, None] + off[None, :] * (1j * dz_r / np.abs(dz_r))[:, None]).ravel()
        lo = complex(pts.real.min() - 2.0 * cell, pts.imag.min() - 2.0 * cell)
        ny = math.ceil((pts.imag.max() - lo.imag) / cell) + 2
        g = (pts - lo) / cell
        keys = np.unique(g.real.astype(np.int64) * ny + g.imag.astype(np.int64))
        centre = lo + cell * ((keys // ny + 0.5) + 1j * (keys % ny + 0.5))
        s_c, d_c = self._project_slow(centre)
        _, dp, ddp = self._local(s_c, 2)
        sp = np.abs(dp)
        kappa = (dp.conj() * ddp).imag / sp**3
        self._g_origin = lo
        self._g_inv = 1.0 / cell
        self._g_ny = ny
        # Dense key -> entry table when the bounding box is small (the ring: ~1e5 cells);
        # otherwise keys are found by binary search.
        n_cells = (int(keys.max()) // ny + 1) * ny
        if n_cells <= _DENSE_GRID_MAX_CELLS:
            table = np.full(n_cells, -1, dtype=np.intp)  # -1: the last entry, far away
            table[keys] = np.arange(keys.size)
            self._g_table: NDArray[np.intp] | None = table
        else:
            self._g_table = None
        self._g_cell = cell
        self._g_keys = keys
        self._g_centre = centre
        self._g_s = s_c
        self._g_grad = (dp / sp).conj() / np.maximum(1.0 - kappa * d_c, 1e-3)

    # ------------------------------------------------------------------ properties
    @property
    def length(self) -> float:
        """Arc length of the path [m] (one lap if closed)."""
        return self._length

    @property
    def closed(self) -> bool:
        """True if the path is a loop."""
        return self._closed

    def __repr__(self) -> str:
        return (f"ReferencePath(length={self._length:.3f} m, closed={self._closed}, "
                f"knots={self._n_int + 1})")

    # ------------------------------------------------------------------ spline evaluation
    def _local(self, s: FloatArray, order: int) -> tuple[ComplexArray, ...]:
        """p(s) and its derivatives up to ``order`` (<= 3) as complex arrays of shape (M,)."""
        length = self._length
        if self._closed:
            sw = s % length
        else:
            sw = np.minimum(np.maximum(s, 0.0), length)
        i = (sw * self._inv_h).astype(np.intp)
        np.minimum(i, self._n_int - 1, out=i)
        np.maximum(i, 0, out=i)  # only acts on NaN input
        t = (sw - i * self._h).astype(np.complex128)
        c0, c1, c2, c3, b3, b2, b6 = self._tab[:, i]
        p = c0 * t
        p += c1
        p *= t
        p += c2
        p *= t
        p += c3
        out = [p]
        if order >= 1 or not self._closed:
            dp = b3 * t
            dp += b2
            dp *= t
            dp += c2
            if order >= 1:
                out.append(dp)
        if order >= 2:
            ddp = b6 * t
            ddp += b2
            out.append(ddp)
        if order >= 3:
            out.append(b6)
        if not self._closed:
            over = s - sw
            ext = over != 0.0
            if ext.any():  # straight continuation beyond the ends
                out[0] = p + over * (dp / np.abs(dp))
                for k in range(2, len(out)):
                    out[k] = np.where(ext, 0.0, out[k])
        return tuple(out)

    def frame_at(self, s: float) -> tuple[float, float, float, float]:
        """Fast scalar path: ``(x_p, y_p, psi, kappa)`` at one arc length ``s``.

        The same spline as :meth:`position`, :meth:`heading` and :meth:`curvature`, evaluated
        in plain Python (a few microseconds, against tens for the array methods on one point):
        the per-step controller calls this.
        """
        # (comparisons in place of min/max: the same values, a third less time)
        if self._closed:
            sw = s % self._length
        else:
            sw = 0.0 if 0.0 > s else s
            if self._length < sw:
                sw = self._length
        i = int(sw * self._inv_h)
        if i > self._n_int - 1:
            i = self._n_int - 1
        elif i < 0:
            i = 0
        t = sw - i * self._h
        c0, c1, c2, c3, b3, b2, b6 = self._tab_py[i]
        p = ((c0 * t + c1) * t + c2) * t + c3
        dp = (b3 * t + b2) * t + c2
        sp = abs(dp)
        kappa = (dp.conjugate() * (b6 * t + b2)).imag / (sp * sp * sp)
        if not self._closed and s != sw:  # straight continuation beyond the ends
            p += (s - sw) * dp / sp
            kappa = 0.0
        return p.real, p.imag, math.atan2(dp.imag, dp.real), kappa

    def project_at(self, x: float, y: float, s_hint: float,
                   iterations: int = 4) -> tuple[float, float, float, float]:
        """Fast scalar eq. 5: ``(s, d, psi, kappa)`` of the point (x, y), by Newton steps on
        the foot point from ``s_hint``; ``psi`` and ``kappa`` are the path's at ``s``.

        For a point whose foot point is within a few metres of ``s_hint`` (a vehicle seen one
        step earlier) this takes a few microseconds; when the steps have not converged
        (a poor hint) it falls back to :meth:`to_frenet`. ``s`` is returned near ``s_hint``
        (not wrapped), so a tracked vehicle keeps a continuous arc length across the seam.
        """
        s = s_hint
        frame_at = self.frame_at
        cos, sin = math.cos, math.sin
        for _ in range(iterations):
            xp, yp, psi, kappa = frame_at(s)
            c, n = cos(psi), sin(psi)
            ex, ey = x - xp, y - yp
            d = -ex * n + ey * c
            scale = 1.0 - kappa * d
            step = (ex * c + ey * n) / (scale if not scale < 1e-6 else 1e-6)
            if abs(step) < 1e-6:  # 1 um: the frame at s is the foot point's to that accuracy
                return s, d, psi, kappa
            s += step
        s_a, d_a = self.to_frenet(np.array([[x, y]]))
        s = float(s_a[0])
        if self._closed:
            s += self._length * round((s_hint - s) / self._length)
        _, _, psi, kappa = self.frame_at(s)
        return s, float(d_a[0]), psi, kappa

    def pose_at(self, s: float, d: float, s_dot: float,
                d_dot: float) -> tuple[float, float, float]:
        """Fast scalar eq. 7: global ``(x, y, theta)`` of the Frenet state ``(s, d, s_dot, d_dot)``.

        Below 1 mm/s the heading is the path's (the velocity's direction is undefined there).
        """
        return self.pose_in_frame(self.frame_at(s), d, s_dot, d_dot)

    @staticmethod
    def pose_in_frame(frame: tuple[float, float, float, float], d: float, s_dot: float,
                      d_dot: float) -> tuple[float, float, float]:
        """:meth:`pose_at` from the :meth:`frame_at` of its ``s`` (a caller that needs that
        frame too computes it once)."""
        xp, yp, psi, kappa = frame
        sin_p, cos_p = math.sin(psi), math.cos(psi)
        along = (1.0 - kappa * d) * s_dot
        # at (near) standstill the direction of a vanishing velocity is noise: keep psi
        theta = psi + math.atan2(d_dot, along) if math.hypot(along, d_dot) > 1e-3 else psi
        theta = math.atan2(math.sin(theta), math.cos(theta))
        return xp - d * sin_p, yp + d * cos_p, theta

    def _frame(self, s: FloatArray, with_rate: bool) -> tuple[Any, ...]:
        """p, unit tangent t (complex), kappa[, dkappa/ds] at s."""
        vals = self._local(s, 3 if with_rate else 2)
        p, dp, ddp = vals[:3]
        sp = np.abs(dp)
        sp3 = sp * sp * sp
        w = dp.conj() * ddp
        kappa = w.imag / sp3
        if not with_rate:
            return p, dp / sp, kappa
        dkappa_du = (dp.conj() * vals[3]).imag / sp3 - 3.0 * kappa * w.real / (sp * sp)
        return p, dp / sp, kappa, dkappa_du / sp

    def position(self, s: ArrayLike) -> FloatArray:
        """Point ``p(s)`` of the path (eq. 7's ``(x_p, y_p)``).

        Parameters
        ----------
        s : float or ndarray of shape (M,)
            Arc length [m].

        Returns
        -------
        ndarray of shape (M, 2)
            Global position [m].
        """
        return _xy(self._local(_as_s(s, "s"), 0)[0])

    def heading(self, s: ArrayLike) -> FloatArray:
        """Heading ``psi(s)`` of the path tangent [rad] in (-pi, pi]; shape (M,)."""
        return np.angle(self._local(_as_s(s, "s"), 1)[1])

    def curvature(self, s: ArrayLike) -> FloatArray:
        """Signed curvature ``kappa(s)`` [1/m], positive for a left turn; shape (M,)."""
        return self._frame(_as_s(s, "s"), False)[2]

    # ------------------------------------------------------------------ eqs. 3-5: global -> Frenet
    def _newton(self, q: ComplexArray, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """One Newton step on f(s) = (p(s) - q) . p'(s) = 0 from s.

        Returns the new s and d = cross(t, q - p) at the new s, from its value at the old s
        and the second-order change along the step (error third order in the step).
        """
        p, dp, ddp = self._local(s, 2)
        w = (p - q).conj()
        wdp = w * dp
        sp = np.abs(dp)
        sp2 = sp * sp
        fp = (w * ddp).real
        fp += sp2
        f = wdp.real
        step = f / np.maximum(fp, 1e-6)
        np.minimum(np.maximum(step, -self._clip, out=step), self._clip, out=step)
        # d at the foot: d(s) - kappa * tangential offset * step / 2, with the tangential
        # offset -f / |p'| (second order in the step).
        corr = (dp.conj() * ddp).imag
        corr *= f
        corr *= step
        corr /= sp2 * sp2
        d = wdp.imag / sp
        d -= 0.5 * corr
        return s - step, d

    def _project_slow(self, q: ComplexArray) -> tuple[FloatArray, FloatArray]:
        """Foot points from the nearest sample (k-d tree search), then three Newton steps."""
        _, idx = self._tree.query(np.column_stack([q.real, q.imag]))
        s = self._samp_s[idx]
        if not self._closed:
            # At an end sample: start from the projection on the end tangent line.
            s = np.where(idx == 0, ((q - self._z0) * self._t0.conjugate()).real, s)
            s = np.where(idx == self._samp_s.size - 1,
                         self._length + ((q - self._z1) * self._t1.conjugate()).real, s)
        s, _ = self._newton(q, s)
        s, _ = self._newton(q, s)
        s, d = self._newton(q, s)
        return self._wrap(s), d

    def _wrap(self, s: FloatArray) -> FloatArray:
        if not self._closed:
            return s
        s = np.remainder(s, self._length)
        return np.minimum(s, self._below_length, out=s)  # remainder may round up to length

    def to_frenet(self, xy: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Eqs. 3 and 5: global position -> Frenet ``(s, d)``.

        ``s`` is the arc length of the nearest point (foot point) of the path and ``d`` the
        signed distance to it, positive to the left of the direction of travel.

        Parameters
        ----------
        xy : array_like of shape (M, 2) or (2,)
            Global positions [m], finite.

        Returns
        -------
        s : ndarray of shape (M,)
            Arc length [m]: in [0, length) on a closed path; on an open path outside
            [0, length] for points past its ends (straight continuation).
        d : ndarray of shape (M,)
            Lateral offset [m].

        Notes
        -----
        Within ``lookup_margin`` of the path, a grid look-up gives a first-order guess of
        ``s`` (a few mm off) and one Newton step on the spline finishes it; farther points
        start from the nearest sample found by a k-d tree. Near the medial axis of the path
        (two branches about equally near, or beyond a centre of curvature) the foot point on
        either branch may be returned.
        """
        q = _as_z(xy, "xy")
        if not np.isfinite(q).all():
            raise ValueError("xy must be finite (no NaN or inf)")
        g = (q - self._g_origin) * self._g_inv
        key = g.real.astype(np.int64) * self._g_ny + g.imag.astype(np.int64)
        if self._g_table is not None:
            pos = self._g_table.take(key, mode="clip")
        else:
            pos = np.searchsorted(self._g_keys, key)
            np.minimum(pos, self._g_keys.size - 1, out=pos)
        e = q - self._g_centre[pos]
        s0 = self._g_s[pos] + (self._g_grad[pos] * e).real
        # False for a key out of range or of a cell not stored (the entry is then another's)
        hit = np.abs(e) <= self._g_cell
        if not hit.all():
            miss = ~hit
            s0[miss], _ = self._project_slow(q[miss])
        s, d = self._newton(q, s0)
        return self._wrap(s), d

    # ------------------------------------------------------------------ eq. 7: Frenet -> global
    def to_global(self, s: ArrayLike, d: ArrayLike) -> FloatArray:
        """Eq. 7 (positions): ``x = x_p - d sin psi``, ``y = y_p + d cos psi``.

        Parameters
        ----------
        s, d : float or ndarray of shape (M,)
            Arc length and lateral offset [m] (broadcast together).

        Returns
        -------
        ndarray of shape (M, 2)
            Global positions [m].
        """
        s_a, d_a = np.broadcast_arrays(_as_s(s, "s"), _as_s(d, "d"))
        p, dp = self._local(s_a, 1)
        return _xy(p + (d_a / np.abs(dp)) * (1j * dp))

    def frenet_heading_to_global(
        self, s: ArrayLike, d: ArrayLike, s_dot: ArrayLike, d_dot: ArrayLike
    ) -> FloatArray:
        """Eq. 7 (heading): ``theta = psi + atan(d_dot / (s_dot (1 - kappa d)))``.

        Computed with ``arctan2(d_dot, s_dot (1 - kappa d))``: equal to the paper's form when
        ``s_dot (1 - kappa d) > 0``, and the direction of the velocity also when reversing;
        ``psi`` at standstill. Wrapped to (-pi, pi].

        Parameters
        ----------
        s, d : float or ndarray of shape (M,)
            Frenet position [m].
        s_dot, d_dot : float or ndarray of shape (M,)
            Frenet rates [m/s].

        Returns
        -------
        ndarray of shape (M,)
            Global heading [rad].
        """
        s_a, d_a, sd, dd = np.broadcast_arrays(
            _as_s(s, "s"), _as_s(d, "d"), _as_s(s_dot, "s_dot"), _as_s(d_dot, "d_dot")
        )
        _, t, kappa = self._frame(s_a, False)
        theta = np.angle(t) + np.arctan2(dd, (1.0 - kappa * d_a) * sd)
        return np.arctan2(np.sin(theta), np.cos(theta))

    # ------------------------------------------------------------------ eqs. 6 and 8: states
    def frenet_to_global_state(
        self,
        s: ArrayLike,
        d: ArrayLike,
        s_dot: ArrayLike,
        d_dot: ArrayLike,
        s_ddot: ArrayLike,
        d_ddot: ArrayLike,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Eqs. 7-8 (exact): Frenet state -> global position, velocity and acceleration.

        ``r = p + d n``, ``r_dot = (1 - kappa d) s_dot t + d_dot n`` (eq. 8),
        ``r_ddot = [(1 - kappa d) s_ddot - kappa' d s_dot^2 - 2 kappa s_dot d_dot] t
        + [d_ddot + kappa (1 - kappa d) s_dot^2] n``.

        Parameters
        ----------
        s, d : float or ndarray of shape (M,)
            Frenet position [m].
        s_dot, d_dot : float or ndarray of shape (M,)
            Rates [m/s].
        s_ddot, d_ddot : float or ndarray of shape (M,)
            Accelerations [m/s^2].

        Returns
        -------
        xy, vel_xy, acc_xy : ndarray of shape (M, 2)
            Global position [m], velocity [m/s], acceleration [m/s^2].
        """
        s_a, d_a, sd, dd, sdd, ddd = np.broadcast_arrays(
            _as_s(s, "s"), _as_s(d, "d"), _as_s(s_dot, "s_dot"), _as_s(d_dot, "d_dot"),
            _as_s(s_ddot, "s_ddot"), _as_s(d_ddot, "d_ddot"),
        )
        p, t, kappa, kappa_p = self._frame(s_a, True)
        g = 1.0 - kappa * d_a
        a_t = g * sdd - kappa_p * d_a * sd * sd - 2.0 * kappa * sd * dd
        a_n = ddd + kappa * g * sd * sd
        return (_xy(p + d_a * (1j * t)), _xy((g * sd + 1j * dd) * t), _xy((a_t + 1j * a_n) * t))

    def global_to_frenet_state(
        self, xy: ArrayLike, vel_xy: ArrayLike, acc_xy: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Eq. 6 (exact form): global position, velocity, acceleration -> Frenet state.

        ``s_dot = v.t / (1 - kappa d)``, ``d_dot = v.n``,
        ``s_ddot = (a.t + kappa' d s_dot^2 + 2 kappa s_dot d_dot) / (1 - kappa d)``,
        ``d_ddot = a.n - kappa (1 - kappa d) s_dot^2``: the exact inverse of
        :meth:`frenet_to_global_state`. Infinite (with a RuntimeWarning) where
        ``1 - kappa d = 0``.

        Parameters
        ----------
        xy : array_like of shape (M, 2) or (2,)
            Global position [m].
        vel_xy : array_like of shape (M, 2) or (2,)
            Global velocity [m/s].
        acc_xy : array_like of shape (M, 2) or (2,)
            Global acceleration [m/s^2].

        Returns
        -------
        s, d, s_dot, d_dot, s_ddot, d_ddot : ndarray of shape (M,)
            Frenet state [m, m, m/s, m/s, m/s^2, m/s^2].
        """
        q = _as_z(xy, "xy")
        v = _as_z(vel_xy, "vel_xy")
        a = _as_z(acc_xy, "acc_xy")
        if v.shape != q.shape:
            raise ValueError(f"vel_xy must have the shape of xy, got {v.size} rows, "
                             f"xy has {q.size}")
        if a.shape != q.shape:
            raise ValueError(f"acc_xy must have the shape of xy, got {a.size} rows, "
                             f"xy has {q.size}")
        s, d = self.to_frenet(xy)
        _, t, kappa, kappa_p = self._frame(s, True)
        tc = t.conj()
        v_loc = v * tc  # (v.t) + i (v.n)
        a_loc = a * tc
        g = 1.0 - kappa * d
        d_dot = v_loc.imag
        s_dot = v_loc.real / g
        s_ddot = (a_loc.real + kappa_p * d * s_dot * s_dot + 2.0 * kappa * s_dot * d_dot) / g
        d_ddot = a_loc.imag - kappa * g * s_dot * s_dot
        return s, d, s_dot, d_dot, s_ddot, d_ddot
