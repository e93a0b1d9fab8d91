"""Quintic polynomial trajectories (paper eqs. 15-17).

Eq. 15 is the quintic ``y(t) = sum_i a_i t^i``, eq. 16 its first two derivatives and eq. 17
the boundary-value system ``M(t_s, t_e) a = b`` with
``b = [y(t_s), y_dot(t_s), y_ddot(t_s), y(t_e), y_dot(t_e), y_ddot(t_e)]``.

Three ways in:

- :func:`boundary_matrix` builds ``M`` (eq. 17), batched over candidates;
- :func:`solve_coefficients` solves eq. 17 in closed form (no ``np.linalg``): it writes the
  quintic in the quintic Hermite basis on the normalised time ``tau = (t - t_s) / T``
  (``T = t_e - t_s``) and expands it back into powers of ``t``;
- :class:`QuinticBasis`, the optimiser's fast path: the six Hermite basis polynomials and
  their first three derivatives tabulated once on a ``tau`` grid, so that the profiles of a
  whole swarm are one small matrix product (see :meth:`QuinticBasis.profiles`).

The longitudinal profile used by the planner is a quintic too (:func:`longitudinal_boundary`):
``s(0), s_dot(0), s_ddot(0)`` given, ``s_dot(T) = v_end``, ``s_ddot(T) = 0`` and the end
position ``s(T) = s(0) + (s_dot(0) + v_end) / 2 * T + s_ddot(0) T^2 / 12``: exactly the end
of the quartic through the other five conditions, so the quintic *is* that quartic
(``a_5 = 0``). This keeps one formula for both directions and two decision variables (``T``,
``v_end``), and it makes replanning consistent: the rest of a plan, seen from any of its own
states with the remaining time and the same ``v_end``, is the same curve (a quartic is fixed by
those five conditions), so a replan can always keep the plan it replaces.

Units: time [s]; ``y`` in whatever unit the boundary values carry ([m] for ``d`` and ``s``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "HERMITE_COEFFS",
    "QuinticBasis",
    "boundary_matrix",
    "evaluate",
    "longitudinal_boundary",
    "rest_to_rest_share_time",
    "solve_coefficients",
]

FloatArray = NDArray[np.float64]

# Quintic Hermite basis on tau in [0, 1]: column k holds the power coefficients (tau^0..tau^5)
# of the polynomial H_k whose boundary vector [H(0), H'(0), H''(0), H(1), H'(1), H''(1)] is the
# k-th unit vector; this is the inverse of M(0, 1). A quintic with boundary values b over a
# duration T is  y(t_s + tau T) = sum_k b_k T^{m_k} H_k(tau)  with m = (0, 1, 2, 0, 1, 2).
HERMITE_COEFFS: FloatArray = np.array(
    [
        # H0     H1     H2     H3     H4     H5
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # tau^0
        [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],  # tau^1
        [0.0, 0.0, 0.5, 0.0, 0.0, 0.0],  # tau^2
        [-10.0, -6.0, -1.5, 10.0, -4.0, 0.5],  # tau^3
        [15.0, 8.0, 1.5, -15.0, 7.0, -1.0],  # tau^4
        [-6.0, -3.0, -0.5, 6.0, -3.0, 0.5],  # tau^5
    ]
)
HERMITE_COEFFS.flags.writeable = False
_T_POWERS = np.array([0, 1, 2, 0, 1, 2])  # m_k: power of T multiplying b_k


def boundary_matrix(t_s: ArrayLike, t_e: ArrayLike) -> FloatArray:
    """Eq. 17: the boundary matrix ``M(t_s, t_e)``.

    Parameters
    ----------
    t_s, t_e : float or ndarray of shape (K,)
        Start and end times [s] (broadcast together).

    Returns
    -------
    ndarray of shape (6, 6), or (K, 6, 6) for array input
        Rows 0-2: value, first and second derivative of ``t^0..t^5`` at ``t_s``;
        rows 3-5: the same at ``t_e``.
    """
    ts, te = np.broadcast_arrays(np.asarray(t_s, dtype=float), np.asarray(t_e, dtype=float))
    scalar = ts.ndim == 0
    ts = np.atleast_1d(ts)
    te = np.atleast_1d(te)
    m = np.zeros(ts.shape + (6, 6))
    for row0, t in ((0, ts), (3, te)):
        p = t[..., None] ** np.arange(6)  # (K, 6): t^0 .. t^5
        m[..., row0, :] = p
        m[..., row0 + 1, 1:] = np.arange(1, 6) * p[..., :5]
        m[..., row0 + 2, 2:] = np.array([2.0, 6.0, 12.0, 20.0]) * p[..., :4]
    return m[0] if scalar else m


def solve_coefficients(t_s: ArrayLike, t_e: ArrayLike, b: ArrayLike) -> FloatArray:
    """Eq. 17 solved in closed form: the coefficients ``a`` with ``M(t_s, t_e) a = b``.

    Parameters
    ----------
    t_s, t_e : float or ndarray of shape (K,)
        Start and end times [s], ``t_e > t_s``.
    b : ndarray of shape (6,) or (K, 6)
        Boundary values ``[y_s, y_dot_s, y_ddot_s, y_e, y_dot_e, y_ddot_e]``.

    Returns
    -------
    ndarray of shape (K, 6), or (6,) when every input is unbatched
        Coefficients ``a_0..a_5`` of eq. 15 in powers of the absolute time ``t``.

    Notes
    -----
    ``c = H diag(T^m) b`` are the coefficients in powers of ``tau``; ``c_j / T^j`` those in
    powers of ``t - t_s``; a binomial shift gives powers of ``t``. Like ``M`` itself this is
    ill-conditioned for ``|t_s| >> T``: prefer ``t_s = 0`` (the planner does).
    """
    b_arr = np.asarray(b, dtype=float)
    if b_arr.shape[-1:] != (6,) or b_arr.ndim > 2:
        raise ValueError(f"b must have shape (6,) or (K, 6), got {b_arr.shape}")
    ts = np.asarray(t_s, dtype=float)
    te = np.asarray(t_e, dtype=float)
    unbatched = b_arr.ndim == 1 and ts.ndim == 0 and te.ndim == 0
    b2 = np.atleast_2d(b_arr)
    ts1 = np.atleast_1d(ts)
    te1 = np.atleast_1d(te)
    dur = te1 - ts1
    if not np.all(dur > 0):
        raise ValueError("t_e must be greater than t_s")
    k = np.broadcast_shapes(b2.shape[:1], ts1.shape, dur.shape)[0]
    b2 = np.broadcast_to(b2, (k, 6))
    ts1 = np.broadcast_to(ts1, (k,))
    dur = np.broadcast_to(dur, (k,))
    scaled = b2 * dur[:, None] ** _T_POWERS  # b_k T^{m_k}
    c = scaled @ HERMITE_COEFFS.T  # (K, 6): powers of tau
    c = c / dur[:, None] ** np.arange(6)  # powers of (t - t_s)
    if unbatched and ts == 0.0 and np.all(np.isfinite(c)):
        # t_s = 0 (the planner's case): the shift below adds (+-0) terms to 0 + c, so this is
        # the same doubles, at a twentieth of the cost
        return 0.0 + c[0]
    # (t - t_s)^j = sum_i C(j, i) t^i (-t_s)^(j - i)
    a = np.zeros((k, 6))
    neg = -ts1
    for j in range(6):
        for i in range(j + 1):
            a[:, i] += c[:, j] * _BINOM[j, i] * neg ** (j - i)
    return a[0] if unbatched else a


_BINOM = np.array([[float(math.comb(j, i)) for i in range(6)] for j in range(6)])


def evaluate(
    a: ArrayLike, t: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Eqs. 15-16 (and the jerk): value and derivatives of quintics at times ``t``.

    Parameters
    ----------
    a : ndarray of shape (K, 6) or (6,)
        Coefficients ``a_0..a_5``.
    t : ndarray of shape (T,) or (K, T)
        Times [s] (a shared grid or one per quintic).

    Returns
    -------
    pos, vel, acc, jerk : ndarray of shape (K, T)
        ``y``, ``y_dot``, ``y_ddot``, ``y_dddot`` (a single quintic gives K = 1).
    """
    a2 = np.atleast_2d(np.asarray(a, dtype=float))
    if a2.ndim != 2 or a2.shape[1] != 6:
        raise ValueError(f"a must have shape (K, 6) or (6,), got {np.shape(a)}")
    t_arr = np.asarray(t, dtype=float)
    if t_arr.ndim > 2:
        raise ValueError(f"t must have shape (T,) or (K, T), got {t_arr.shape}")
    tt = np.atleast_2d(t_arr)
    c = [a2[:, i : i + 1] for i in range(6)]
    pos = ((((c[5] * tt + c[4]) * tt + c[3]) * tt + c[2]) * tt + c[1]) * tt + c[0]
    vel = (((5.0 * c[5] * tt + 4.0 * c[4]) * tt + 3.0 * c[3]) * tt + 2.0 * c[2]) * tt + c[1]
    acc = ((20.0 * c[5] * tt + 12.0 * c[4]) * tt + 6.0 * c[3]) * tt + 2.0 * c[2]
    jerk = (60.0 * c[5] * tt + 24.0 * c[4]) * tt + 6.0 * c[3]
    return pos, vel, acc, jerk


def evaluate_at(a: tuple[float, ...] | FloatArray, t: float) -> tuple[float, float, float]:
    """Eq. 16 for one quintic at one time, in plain Python: ``(y, y_dot, y_ddot)``.

    The scalar companion of :func:`evaluate` (a microsecond instead of tens) for the
    controller's per-step pose.
    """
    if type(a) is np.ndarray and a.ndim == 1 and a.dtype == np.float64:
        c0, c1, c2, c3, c4, c5 = a.tolist()  # the same floats, 1 us sooner
    else:
        c0, c1, c2, c3, c4, c5 = (float(v) for v in a)
    pos = ((((c5 * t + c4) * t + c3) * t + c2) * t + c1) * t + c0
    vel = (((5.0 * c5 * t + 4.0 * c4) * t + 3.0 * c3) * t + 2.0 * c2) * t + c1
    acc = ((20.0 * c5 * t + 12.0 * c4) * t + 6.0 * c3) * t + 2.0 * c2
    return pos, vel, acc


def longitudinal_boundary(
    s0: ArrayLike, s_dot0: ArrayLike, s_ddot0: ArrayLike, v_end: ArrayLike, duration: ArrayLike,
    ramp_delay: ArrayLike = 0.0,
) -> FloatArray:
    """Boundary vector ``b`` of the planner's longitudinal quintic (module docstring).

    Parameters
    ----------
    s0, s_dot0, s_ddot0 : float or ndarray of shape (K,)
        Start position [m], speed [m/s] and acceleration [m/s^2] along the reference.
    v_end : float or ndarray of shape (K,)
        End speed along the reference [m/s] (the end acceleration is 0).
    duration : float or ndarray of shape (K,)
        ``T`` [s], > 0.
    ramp_delay : float or ndarray of shape (K,)
        ``r`` in [0, 1): the share of the speed change left out of the distance covered, as
        if the speed held ``s_dot0`` for ``r T`` and then ramped to ``v_end``. With ``r = 0`` the
        profile is a quartic (``a_5 = 0``); a larger ``r`` holds the speed back early in the
        manoeuvre and changes it late.

    Returns
    -------
    ndarray of shape (K, 6)
        ``[s0, s_dot0, s_ddot0, s_end, v_end, 0]`` with
        ``s_end = s0 + (s_dot0 (1 + r) + v_end (1 - r)) T / 2 + s_ddot0 T^2 / 12``.
    """
    s0, sd0, sdd0, ve, dur, rd = np.broadcast_arrays(
        *(np.atleast_1d(np.asarray(x, dtype=float)) for x in (s0, s_dot0, s_ddot0, v_end,
                                                               duration, ramp_delay))
    )
    end = s0 + 0.5 * (sd0 * (1.0 + rd) + ve * (1.0 - rd)) * dur + sdd0 * dur * dur / 12.0
    return np.stack([s0, sd0, sdd0, end, ve, np.zeros_like(s0)], axis=-1)


@dataclass(frozen=True)
class QuinticBasis:
    """The quintic Hermite basis and its derivatives tabulated on a normalised time grid.

    For a quintic with boundary values ``b`` (eq. 17 with ``t_s = 0``, ``t_e = T``) at the
    times ``t = tau T``::

        y^{(r)}(tau T) = T^{-r} sum_k b_k T^{m_k} H_k^{(r)}(tau),   m = (0, 1, 2, 0, 1, 2)

    so a batch of quintics is one ``(K, 6) @ (6, 4 n)`` product and a scaling by ``T^{-r}``.

    Attributes
    ----------
    tau : ndarray of shape (n,)
        The normalised times in [0, 1].
    table : ndarray of shape (4, 6, n)
        ``table[r, k] = H_k^{(r)}(tau)`` for the derivative orders r = 0..3.
    """

    tau: FloatArray
    table: FloatArray

    @classmethod
    def on_grid(cls, n_samples: int) -> QuinticBasis:
        """The basis on ``n_samples`` equally spaced ``tau`` in [0, 1] (ends included)."""
        if not isinstance(n_samples, (int, np.integer)) or n_samples < 2:
            raise ValueError(f"n_samples must be an integer >= 2, got {n_samples!r}")
        return _grid_basis(int(n_samples))

    @classmethod
    def at(cls, tau: ArrayLike) -> QuinticBasis:
        """The basis at the given normalised times ``tau`` (1-D)."""
        tau_arr = np.asarray(tau, dtype=float)
        if tau_arr.ndim != 1 or tau_arr.size < 1:
            raise ValueError(f"tau must be a non-empty 1-D array, got shape {tau_arr.shape}")
        pw = tau_arr[None, :] ** np.arange(6)[:, None]  # (6, n): tau^j
        table = np.zeros((4, 6, tau_arr.size))
        coeffs = HERMITE_COEFFS.copy()  # (power j, basis k)
        for r in range(4):
            table[r] = coeffs.T @ pw
            # differentiate: coefficient of tau^(j-1) becomes j * c_j
            coeffs = np.vstack([coeffs[1:] * np.arange(1, 6)[:, None], np.zeros((1, 6))])
        tau_arr = tau_arr.copy()
        tau_arr.flags.writeable = False
        table.flags.writeable = False
        return cls(tau=tau_arr, table=table)

    @property
    def n_samples(self) -> int:
        return int(self.tau.size)

    def profiles(self, b: ArrayLike, duration: ArrayLike, order: int = 3) -> FloatArray:
        """Value and derivatives of a batch of quintics on the grid.

        Parameters
        ----------
        b : ndarray of shape (K, 6) or (6,)
            Boundary values (eq. 17 with ``t_s = 0``).
        duration : float or ndarray of shape (K,)
            ``T = t_e`` [s], > 0.
        order : int
            Highest derivative returned (0..3).

        Returns
        -------
        ndarray of shape (order + 1, K, n)
            ``out[r]`` is the r-th time derivative at ``t = tau T``.
        """
        if order not in (0, 1, 2, 3):
            raise ValueError(f"order must be 0, 1, 2 or 3, got {order!r}")
        b2 = np.atleast_2d(np.asarray(b, dtype=float))
        dur = np.atleast_1d(np.asarray(duration, dtype=float))
        if b2.shape[-1] != 6:
            raise ValueError(f"b must have shape (K, 6) or (6,), got {np.shape(b)}")
        if not np.all(dur > 0):
            raise ValueError("duration must be > 0")
        scaled = b2 * dur[:, None] ** _T_POWERS  # (K, 6)
        out = np.einsum("kj,rjn->rkn", scaled, self.table[: order + 1])
        out /= dur[None, :, None] ** np.arange(order + 1)[:, None, None]
        return out

    def times(self, duration: ArrayLike) -> FloatArray:
        """The sample times ``tau T`` [s], shape (K, n)."""
        dur = np.atleast_1d(np.asarray(duration, dtype=float))
        return dur[:, None] * self.tau[None, :]


@functools.lru_cache(maxsize=256)
def _grid_basis(n_samples: int) -> QuinticBasis:
    """:meth:`QuinticBasis.on_grid`, built once per grid (its arrays are read-only, so every
    problem on that grid shares them: a plan builds two, the search's and the dense check's)."""
    return QuinticBasis.at(np.linspace(0.0, 1.0, n_samples))


def rest_to_rest_share_time(share: float) -> float:
    """The share of its duration ``tau`` in [0, 1] at which a rest-to-rest quintic
    ``10 tau^3 - 15 tau^4 + 6 tau^5`` has covered ``share`` (in [0, 1]) of its shift."""
    f = min(max(float(share), 0.0), 1.0)
    lo, hi = 0.0, 1.0
    for _ in range(48):  # bisection: the polynomial rises monotonically on [0, 1]
        mid = 0.5 * (lo + hi)
        if mid * mid * mid * (10.0 - 15.0 * mid + 6.0 * mid * mid) < f:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
