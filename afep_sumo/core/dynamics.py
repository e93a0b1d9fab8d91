"""Vehicle dynamics of a planned or executed trajectory and the limits of eq. 18.

Eq. 18 bounds four quantities along a trajectory::

    |a_y|     <= a_y_max = a_y_max_g * g
    |psi_dot| <= mu g / max(v_x, v_floor)
    |beta|    <= beta_max
    |delta|   <= delta_max       (on the steering reference below)

The quantities come from a kinematic single-track (bicycle) model whose reference point
follows the trajectory:

- path curvature ``kappa``: exact, from the Frenet rates (:func:`frenet_dynamics`) or from
  global samples by finite differences (:func:`global_trajectory_dynamics`);
- ground speed ``v``; tangential acceleration ``a = v_dot``;
- lateral acceleration ``a_y = v^2 kappa``: the normal (centripetal) component only; the
  tangential part is ``accel`` and is limited separately by the planner;
- yaw rate ``psi_dot = v kappa`` (no side-slip rate term: the heading of the vehicle follows
  the path tangent);
- steering ``delta = atan(wheelbase kappa)``: the kinematic bicycle with the trajectory taken as
  the path of the rear axle, so the longitudinal speed of eq. 18 is ``v_x = v``;
- side slip at the centre of gravity ``beta = atan(lr tan(delta) / wheelbase) = atan(lr kappa)``;
- road-following steering ``delta_road = atan(wheelbase kappa_road)`` with ``kappa_road`` the
  curvature of the road at the vehicle's lateral offset (``kappa_r / (1 - kappa_r d)`` for a
  reference curvature ``kappa_r``), and the manoeuvre steering ``delta - delta_road``.
  The steering limit applies to the manoeuvre steering when ``params.steer_reference ==
  "road"`` (BRIEF: following the 65.5 m lane alone needs 2.36 deg) and to ``delta`` when
  ``"absolute"``.

The Frenet formulas neglect ``kappa_r'`` (the change of the reference curvature along ``s``):
exact on the ring (constant curvature); elsewhere the neglected terms are ``kappa_r' s_dot^2 d``
in the tangential acceleration of the offset point, small against the lateral terms for the
lane offsets and clothoid rates of the scenarios.

:func:`limit_margins` turns the quantities into the normalised constraint values
``g_j = max_t |q_j| / limit_j - 1`` (feasible where ``g_j <= 0``) that the planner hands to the
optimiser (eq. 23). Units: [m], [s], [rad], [1/m]; limits in degrees in ``PlannerParams`` are
converted here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from afep_sumo.core.params import PlannerParams, SteerReference

__all__ = [
    "LIMIT_NAMES",
    "DynamicsProfile",
    "Limits",
    "TraceDynamics",
    "frenet_dynamics",
    "global_trajectory_dynamics",
    "limit_margins",
    "limits",
    "offset_curvature",
]

FloatArray = NDArray[np.float64]

LIMIT_NAMES: tuple[str, ...] = ("lat_accel", "yaw_rate", "slip", "steer")
_TINY_SPEED = 1e-6  # [m/s] floor in the divisions by the speed (keeps standstill finite)
#: Below this speed [m/s] a sample's path curvature is taken as the road's at its offset: a
#: vehicle at rest has no path to bend, and the rates' 0 / 0 would read a straight path, that
#: is the whole road-following steering as manoeuvre steering (a plan starting from rest
#: failed its steering limit at its first sample, however gentle its path).
STANDSTILL_MPS = 1e-4


@dataclass(frozen=True)
class DynamicsProfile:
    """Kinematic quantities along one trajectory or a batch (all arrays of one shape).

    Attributes
    ----------
    speed : ground speed ``v`` [m/s]
    accel : tangential acceleration ``v_dot`` [m/s^2]
    curvature : path curvature ``kappa`` [1/m], positive to the left
    lat_accel : ``a_y = v^2 kappa`` [m/s^2]
    lat_jerk : ``d a_y / dt`` [m/s^3]
    yaw_rate : ``psi_dot = v kappa`` [rad/s]
    slip : side slip ``beta`` at the centre of gravity [rad]
    steer_abs : kinematic steering ``delta = atan(wheelbase kappa)`` [rad]
    steer_road : road-following steering ``atan(wheelbase kappa_road)`` [rad]
    steer_manoeuvre : ``steer_abs - steer_road`` [rad]
    """

    speed: FloatArray
    accel: FloatArray
    curvature: FloatArray
    lat_accel: FloatArray
    lat_jerk: FloatArray
    yaw_rate: FloatArray
    slip: FloatArray
    steer_abs: FloatArray
    steer_road: FloatArray
    steer_manoeuvre: FloatArray


@dataclass(frozen=True)
class TraceDynamics:
    """Dynamics of a globally sampled trajectory (:func:`global_trajectory_dynamics`).

    Attributes
    ----------
    t : ndarray of shape (T,)
        Sample times [s].
    heading : ndarray of shape (T,)
        Direction of the velocity [rad], unwrapped.
    dynamics : DynamicsProfile
        The quantities at the samples, arrays of shape (T,).
    """

    t: FloatArray
    heading: FloatArray
    dynamics: DynamicsProfile


@dataclass(frozen=True)
class Limits:
    """The eq. 18 limits in SI units (see :func:`limits`)."""

    lat_accel: float  # a_y_max [m/s^2]
    yaw_accel: float  # mu g [m/s^2]: |psi_dot| * max(v_x, v_floor) <= mu g
    slip: float  # beta_max [rad]
    steer: float  # delta_max [rad]
    steer_road: bool  # True: the steering limit applies to the manoeuvre steering


def limits(params: PlannerParams) -> Limits:
    """The eq. 18 limits of ``params`` in SI units.

    Nothing to check here: :class:`PlannerParams` refuses, when it is made, a limit that is not
    a finite number > 0 (``a_y_max_g``, ``mu``, ``beta_max_deg``, ``delta_max_deg``,
    ``g_mps2``; their declared ranges) and a ``steer_reference`` other than road / absolute.
    """
    return Limits(
        lat_accel=params.a_y_max_g * params.g_mps2,
        yaw_accel=params.mu * params.g_mps2,
        slip=math.radians(params.beta_max_deg),
        steer=math.radians(params.delta_max_deg),
        steer_road=params.steer_reference == SteerReference.ROAD,
    )


def offset_curvature(kappa_r: ArrayLike, d: ArrayLike) -> FloatArray:
    """Curvature of the curve at constant offset ``d`` from a reference of curvature ``kappa_r``.

    ``kappa_r / (1 - kappa_r d)`` [1/m]: on a CCW circle of radius R (``kappa_r = 1/R``) the
    offset curve is the circle of radius ``R - d``. Valid for ``1 - kappa_r d > 0``.
    """
    kr = np.asarray(kappa_r, dtype=float)
    return kr / (1.0 - kr * np.asarray(d, dtype=float))


def _steering(
    curvature: FloatArray, kappa_road: FloatArray, params: PlannerParams
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """slip, steer_abs, steer_road, steer_manoeuvre from the path and road curvatures."""
    wb = params.wheelbase_m
    steer_abs = np.arctan(wb * curvature)
    steer_road = np.arctan(wb * kappa_road)
    slip = np.arctan(params.lr_m * np.tan(steer_abs) / wb)
    return slip, steer_abs, steer_road, steer_abs - steer_road


def frenet_dynamics(
    s_dot: ArrayLike,
    s_ddot: ArrayLike,
    s_dddot: ArrayLike,
    d: ArrayLike,
    d_dot: ArrayLike,
    d_ddot: ArrayLike,
    d_dddot: ArrayLike,
    kappa_r: ArrayLike,
    params: PlannerParams,
) -> DynamicsProfile:
    """Dynamics of a trajectory given in the Frenet frame (exact up to ``kappa_r'``).

    With ``u = s_dot (1 - kappa_r d)`` (speed along the tangent) and ``w = d_dot`` (along the
    normal): ``v = sqrt(u^2 + w^2)``; the heading is ``psi_r(s) + atan2(w, u)``, so
    ``psi_dot = kappa_r s_dot + (u w_dot - w u_dot) / v^2`` with
    ``u_dot = s_ddot (1 - kappa_r d) - kappa_r s_dot d_dot``; ``kappa = psi_dot / v``,
    ``a_y = v psi_dot``, ``a = (u u_dot + w w_dot) / v`` and the lateral jerk
    ``v_dot psi_dot + v psi_ddot`` (analytic, from the third derivatives).

    Parameters
    ----------
    s_dot, s_ddot, s_dddot : ndarray of shape (K, T) or (T,)
        Rates of the arc length [m/s, m/s^2, m/s^3].
    d, d_dot, d_ddot, d_dddot : ndarray, same shape
        Lateral offset and its rates [m, m/s, m/s^2, m/s^3].
    kappa_r : float or ndarray broadcastable to that shape
        Reference curvature at the samples' ``s`` [1/m].
    params : PlannerParams
        Vehicle geometry (``wheelbase_m``, ``lr_m``).

    Returns
    -------
    DynamicsProfile
        Arrays of the broadcast shape; ``steer_road`` uses ``offset_curvature(kappa_r, d)``.
    """
    sd, sdd, sddd, dd0, w, wd, wdd, kr = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (s_dot, s_ddot, s_dddot, d, d_dot, d_ddot,
                                               d_dddot, kappa_r))
    )
    om = 1.0 - kr * dd0
    u = sd * om
    u_dot = sdd * om - kr * sd * w
    u_ddot = sddd * om - 2.0 * kr * sdd * w - kr * sd * wd
    dsq = np.maximum(u * u + w * w, _TINY_SPEED**2)
    v = np.sqrt(dsq)
    num = u * wd - w * u_dot
    num_dot = u * wdd - w * u_ddot
    dsq_dot = 2.0 * (u * u_dot + w * wd)
    yaw = kr * sd + num / dsq
    yaw_dot = kr * sdd + (num_dot * dsq - num * dsq_dot) / (dsq * dsq)
    v_dot = 0.5 * dsq_dot / v
    curvature = np.where(v < STANDSTILL_MPS, kr / om, yaw / v)
    lat_accel = v * yaw
    lat_jerk = v_dot * yaw + v * yaw_dot
    slip, steer_abs, steer_road, steer_man = _steering(curvature, kr / om, params)
    return DynamicsProfile(
        speed=v, accel=v_dot, curvature=curvature, lat_accel=lat_accel, lat_jerk=lat_jerk,
        yaw_rate=yaw, slip=slip, steer_abs=steer_abs, steer_road=steer_road,
        steer_manoeuvre=steer_man,
    )


def global_trajectory_dynamics(
    t: ArrayLike,
    x: ArrayLike,
    y: ArrayLike,
    params: PlannerParams,
    kappa_road: ArrayLike | None = None,
) -> TraceDynamics:
    """Dynamics of a globally sampled trajectory by finite differences (e.g. a SUMO trace).

    Second-order differences (``np.gradient``, also at the ends) give the velocity and
    acceleration; ``kappa = (x' y'' - y' x'') / v^3``, ``a = (x' x'' + y' y'') / v``, and the
    lateral jerk is the difference of ``a_y``. Accuracy is O(dt^2) for smooth trajectories.

    Parameters
    ----------
    t : ndarray of shape (T,)
        Strictly increasing times [s], T >= 3.
    x, y : ndarray of shape (T,)
        Positions [m] (the point the plan tracks: the vehicle's centre).
    params : PlannerParams
        Vehicle geometry.
    kappa_road : float or ndarray of shape (T,), optional
        Road curvature at the vehicle's lateral offset [1/m] for the road-following steering;
        None means 0 (``steer_manoeuvre == steer_abs``).

    Returns
    -------
    TraceDynamics
    """
    t_a = np.asarray(t, dtype=float)
    x_a = np.asarray(x, dtype=float)
    y_a = np.asarray(y, dtype=float)
    if t_a.ndim != 1 or t_a.size < 3:
        raise ValueError(f"t must be a 1-D array of at least 3 times, got shape {t_a.shape}")
    if x_a.shape != t_a.shape or y_a.shape != t_a.shape:
        raise ValueError(f"x and y must have the shape of t {t_a.shape}")
    if not np.all(np.diff(t_a) > 0):
        raise ValueError("t must be strictly increasing")
    if not (np.all(np.isfinite(x_a)) and np.all(np.isfinite(y_a)) and np.all(np.isfinite(t_a))):
        raise ValueError("t, x and y must be finite")
    xd = np.gradient(x_a, t_a, edge_order=2)
    yd = np.gradient(y_a, t_a, edge_order=2)
    xdd = np.gradient(xd, t_a, edge_order=2)
    ydd = np.gradient(yd, t_a, edge_order=2)
    v = np.maximum(np.hypot(xd, yd), _TINY_SPEED)
    curvature = (xd * ydd - yd * xdd) / v**3
    accel = (xd * xdd + yd * ydd) / v
    lat_accel = v * v * curvature
    lat_jerk = np.gradient(lat_accel, t_a, edge_order=2)
    kr = np.zeros_like(t_a) if kappa_road is None else np.broadcast_to(
        np.asarray(kappa_road, dtype=float), t_a.shape)
    slip, steer_abs, steer_road, steer_man = _steering(curvature, kr, params)
    prof = DynamicsProfile(
        speed=v, accel=accel, curvature=curvature, lat_accel=lat_accel, lat_jerk=lat_jerk,
        yaw_rate=v * curvature, slip=slip, steer_abs=steer_abs, steer_road=np.array(steer_road),
        steer_manoeuvre=steer_man,
    )
    return TraceDynamics(t=t_a, heading=np.unwrap(np.arctan2(yd, xd)), dynamics=prof)


def limit_margins(
    profile: DynamicsProfile, params: PlannerParams, *, v_floor_mps: float = 0.1
) -> FloatArray:
    """Eq. 18 as normalised constraint values ``g_j = max_t |q_j| / limit_j - 1``.

    Parameters
    ----------
    profile : DynamicsProfile
        Arrays of shape (K, T) (a batch) or (T,) (one trajectory).
    params : PlannerParams
        The limits (``a_y_max_g``, ``mu``, ``beta_max_deg``, ``delta_max_deg``,
        ``steer_reference``).
    v_floor_mps : float
        ``eps`` of the yaw-rate limit ``mu g / max(v_x, eps)`` [m/s] (``v_x = v``, the
        rear-axle speed of the kinematic model).

    Returns
    -------
    ndarray of shape (K, 4) or (4,)
        Columns in :data:`LIMIT_NAMES` order: lateral acceleration, yaw rate, side slip,
        steering (manoeuvre or absolute, per ``steer_reference``); feasible where <= 0.
    """
    if not (math.isfinite(v_floor_mps) and v_floor_mps > 0):
        raise ValueError(f"v_floor_mps must be a finite number > 0, got {v_floor_mps!r}")
    lim = limits(params)
    steer = profile.steer_manoeuvre if lim.steer_road else profile.steer_abs
    vals = (
        np.abs(profile.lat_accel) / lim.lat_accel,
        np.abs(profile.yaw_rate) * np.maximum(profile.speed, v_floor_mps) / lim.yaw_accel,
        np.abs(profile.slip) / lim.slip,
        np.abs(steer) / lim.steer,
    )
    return np.stack([q.max(axis=-1) for q in vals], axis=-1) - 1.0
