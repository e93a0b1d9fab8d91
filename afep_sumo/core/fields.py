"""The AFEP risk fields: attraction U_a (eq. 9), front repulsion U_b (eqs. 10-13), lane-change
risk U_c with its feasibility Phi (eq. 14), the total field and its rate (eq. 25).

Readings (the full table is in ``docs/paper_mapping.md``, "Risk fields"):

- The paper's angle theta of a vehicle is its polar angle; on a general road ``theta = s / r1``
  (Frenet arc length over the reference radius ``RoadInfo.r1``). Angular gaps are differences.
- U_a (eq. 9) = alpha (arc_remaining / r1)^2 + beta ||X - X_ref(lane)||_W^2 with
  ``arc_remaining = (s_goal - s)(1 - kappa_ref d)``; on the ring this is ``R (2 pi - theta)``.
  ``||.||_W^2 = w_lat (d - d_lane)^2 + w_speed (v_des - v_ref_lane)^2 + w_heading psi_e^2``:
  the speed term compares the lane's achievable speed with the speed the ego wants.
- U_b (eq. 10) = gamma (Delta_theta / gap_angle) exp(-dist^2 / (2 sigma^2)), the gap angle
  floored at ``min_gap_angle_deg``; gamma (eq. 12) and sigma (eq. 13) use speeds clipped at 0.
  Eq. 11 is its analytic gradient with respect to the ego's global position.
- U_c (eq. 14) = lambda_c |num / max(den, min_denominator_mps)| Phi, Phi = gap acceptance.
- U_total = U_a(current lane) + U_b + U_c(best adjacent lane); eq. 25 is the chain rule
  evaluated by a central difference of U_total along the scene's own kinematics.

Every formula is written once, in a private kernel that takes an operations table (``_MATH``
for Python floats, the fast path for one scene; ``_NUMPY`` for arrays, the path for grids), so
the scalar and the vectorised versions cannot drift apart. Within the documented domain
(magnitudes up to about 1e100 in SI units) every function returns finite values.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from afep_sumo.core.params import PlannerParams
from afep_sumo.core.scene import Agent, RoadInfo, Scene, fast_init

__all__ = [
    "LaneChangeRisk",
    "adjacent_lanes",
    "attraction",
    "attraction_for_lane",
    "best_adjacent_lane",
    "field_maps",
    "front_repulsion",
    "goal_arc_remaining",
    "heading_error",
    "lane_change_field",
    "lane_change_risk",
    "lane_preference_key",
    "lane_reference",
    "propagate_scene",
    "repulsion",
    "repulsion_gamma",
    "repulsion_gradient",
    "repulsion_sigma",
    "repulsive_force",
    "total_field",
    "total_field_rate",
]

FloatArray = NDArray[np.float64]
ToGlobal = Callable[[NDArray[np.float64], NDArray[np.float64]], ArrayLike]

# The Frenet metric (1 - kappa d) is floored here where it divides (the gradient of eq. 11):
# it only reaches 0 at the centre of curvature, where the Frenet frame is undefined.
_MIN_METRIC = 1e-3


@dataclass(frozen=True, slots=True)
class _Ops:
    """The handful of non-arithmetic operations the kernels need, for floats or arrays."""

    exp: Callable
    atan2: Callable
    abs: Callable
    maximum: Callable
    minimum: Callable
    where: Callable
    mod: Callable


def _where_scalar(cond: bool, a: float, b: float) -> float:
    return a if cond else b


_MATH = _Ops(
    exp=math.exp,
    atan2=math.atan2,
    abs=abs,
    maximum=max,
    minimum=min,
    where=_where_scalar,
    mod=operator.mod,
)
_NUMPY = _Ops(
    exp=np.exp,
    atan2=np.arctan2,
    abs=np.abs,
    maximum=np.maximum,
    minimum=np.minimum,
    where=np.where,
    mod=np.mod,
)


@fast_init
@dataclass(frozen=True)
class LaneChangeRisk:
    """U_c of eq. 14 for one target lane, with the parts of its feasibility Phi.

    Attributes
    ----------
    u_c : float
        The lane-change risk field [-].
    phi : float
        Feasibility Phi >= 1 (1 when both gaps are acceptable) [-].
    lead_gap_m, follow_gap_m : float
        Bumper-to-bumper gaps along s to the target-lane leader and follower [m]
        (negative when the bodies overlap along s).
    lead_gap_required_m, follow_gap_required_m : float
        The gaps the acceptance test asks for [m].
    ratio : float
        |numerator / denominator| of eq. 14 [-].
    numerator_mps : float
        v_ego - max(v_rear, v_adj) + xi Delta_theta [m/s].
    denominator_mps : float
        (v_adj - v_rear) + xi (theta_adj - theta_rear), after the floor [m/s].
    """

    u_c: float
    phi: float
    lead_gap_m: float
    follow_gap_m: float
    lead_gap_required_m: float
    follow_gap_required_m: float
    ratio: float
    numerator_mps: float
    denominator_mps: float


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------


def _check(road: RoadInfo) -> None:
    """Reject a road that would make a field divide by zero.

    The parameters need no check here: every :class:`PlannerParams` is checked against its
    declared ranges when it is made (``params.check_params``), and those ranges already keep
    each field's divisors positive (``v_safe_mps``, ``sigma0_m``, ``min_gap_angle_deg``,
    ``min_denominator_mps``, ``gap_min_m``, ``follow_safe_decel_mps2`` > 0; the time gaps,
    ``sigma_lambda`` and ``virtual_gap_m`` >= 0).
    """
    if road.r1 > 0.0 and (road.length > 0.0 or not road.closed):
        return  # the fast path: one expression, no allocation
    if not road.r1 > 0.0:
        raise ValueError(f"road.r1 must be > 0, got {road.r1!r}")
    raise ValueError(f"road.length must be > 0 on a closed road, got {road.length!r}")


def _check_lane(road: RoadInfo, lane: int, name: str = "lane") -> None:
    if not 0 <= lane < len(road.lane_offsets):
        raise ValueError(
            f"{name} must be a lane index in [0, {len(road.lane_offsets)}), got {lane!r}"
        )


# --------------------------------------------------------------------------------------------
# kernels: one implementation per formula, for floats (_MATH) and arrays (_NUMPY)
# --------------------------------------------------------------------------------------------


def _goal_remaining(o: _Ops, s, goal_s: float, length: float, closed: bool):
    """s_goal - s along the reference; on a closed road the next pass, in (0, length]."""
    if not closed:
        return goal_s - s
    rem = o.mod(goal_s - s, length)
    return o.where(rem <= 0.0, rem + length, rem)


def _heading_error(o: _Ops, s_dot, d_dot, kappa: float, d):
    """Eq. 7's heading offset arctan(d_dot / (s_dot (1 - kappa d))), defined at s_dot = 0."""
    return o.atan2(d_dot, o.abs(s_dot * (1.0 - kappa * d)))


def _lane_ref_speed(o: _Ops, centre_gap, bumper_gap, v_leader, v_des: float, horizon: float):
    """v_ref of a lane: min(v_des, v_leader) when its leader is ahead and within the horizon."""
    limited = (centre_gap >= 0.0) & (bumper_gap <= horizon)
    return o.where(limited, o.minimum(v_des, v_leader), v_des)


def _attraction(
    rem, d, d_arc, speed, psi_e, d_lane, v_ref, kappa: float, r1: float, p: PlannerParams
):
    """Eq. 9 on already-resolved inputs (pure arithmetic: floats and arrays alike)."""
    arc = rem * (1.0 - kappa * d_arc) / r1
    dl = d - d_lane
    dv = speed - v_ref
    track = p.w_lat * dl * dl + p.w_speed * dv * dv + p.w_heading * psi_e * psi_e
    return p.alpha * arc * arc + p.beta * track


def _gamma(o: _Ops, v_ego, v_front, p: PlannerParams):
    """Eq. 12 with speeds clipped at 0 (a reversing vehicle counts as stopped)."""
    ve = o.maximum(v_ego, 0.0)
    vf = o.maximum(v_front, 0.0)
    return p.gamma0 * (1.0 + (p.gamma_alpha * ve + p.gamma_beta * vf) / p.v_safe_mps)


def _sigma(o: _Ops, v_ego, v_front, p: PlannerParams):
    """Eq. 13 with speeds clipped at 0, so sigma >= sigma0 > 0."""
    vmax = o.maximum(o.maximum(v_ego, v_front), 0.0)
    return p.sigma0_m * (1.0 + p.sigma_lambda * vmax / p.v_safe_mps)


def _repulsion_parts(o: _Ops, dist_sq, gap_s, v_ego, v_front, r1: float, p: PlannerParams):
    """Eq. 10's factors: (gamma, sigma, raw gap angle, floored gap angle, ratio, exponential)."""
    gamma = _gamma(o, v_ego, v_front, p)
    sigma = _sigma(o, v_ego, v_front, p)
    gap_raw = gap_s / r1
    gap = o.maximum(gap_raw, math.radians(p.min_gap_angle_deg))
    ratio = math.radians(p.delta_theta_deg) / gap
    expo = o.exp(-dist_sq / (2.0 * sigma * sigma))
    return gamma, sigma, gap_raw, gap, ratio, expo


def _lane_change_parts(
    o: _Ops, v_ego, v_lead, v_fol, lead_cg, fol_cg, len_ego, len_lead, len_fol, r1, p
):
    """Eq. 14 and Phi. ``lead_cg = s_lead - s_ego``, ``fol_cg = s_ego - s_fol`` (centres)."""
    xi = p.xi_mps_per_rad
    s2 = (lead_cg + fol_cg) / r1  # theta_adj - theta_rear [rad]
    num = v_ego - o.maximum(v_fol, v_lead) + xi * math.radians(p.delta_theta_deg)
    den = o.maximum((v_lead - v_fol) + xi * s2, p.min_denominator_mps)
    ratio = o.abs(num) / den
    lead_gap = lead_cg - 0.5 * (len_ego + len_lead)
    follow_gap = fol_cg - 0.5 * (len_ego + len_fol)
    ve = o.maximum(v_ego, 0.0)
    vf = o.maximum(v_fol, 0.0)
    lead_req = p.gap_min_m + p.lead_time_gap_s * ve
    closing = o.maximum(vf - ve, 0.0)
    follow_req = (
        p.gap_min_m
        + p.follow_time_gap_s * vf
        + closing * closing / (2.0 * p.follow_safe_decel_mps2)
    )
    short = (
        o.maximum(lead_req - lead_gap, 0.0) / lead_req
        + o.maximum(follow_req - follow_gap, 0.0) / follow_req
    )
    phi = 1.0 + p.phi_gain * short
    u_c = p.lambda_c * ratio * phi
    return u_c, phi, lead_gap, follow_gap, lead_req, follow_req, ratio, num, den


# --------------------------------------------------------------------------------------------
# vectorised (array) API
# --------------------------------------------------------------------------------------------


def goal_arc_remaining(s: ArrayLike, road: RoadInfo) -> NDArray[np.float64]:
    """Remaining reference arc to the goal, ``goal_s - s`` (next pass on a closed road).

    Parameters
    ----------
    s : array_like of shape (...)
        Arc length [m].
    road : RoadInfo

    Returns
    -------
    ndarray of shape (...)
        [m]; in (0, road.length] on a closed road.
    """
    return np.asarray(
        _goal_remaining(_NUMPY, np.asarray(s, dtype=float), road.goal_s, road.length, road.closed),
        dtype=float,
    )


def heading_error(s_dot: ArrayLike, d_dot: ArrayLike, kappa: float, d: ArrayLike):
    """Heading relative to the road, ``atan2(d_dot, |s_dot (1 - kappa d)|)`` (eq. 7) [rad]."""
    return _heading_error(_NUMPY, np.asarray(s_dot, float), np.asarray(d_dot, float), kappa,
                          np.asarray(d, float))


def attraction(
    arc_remaining_ref: ArrayLike,
    d: ArrayLike,
    speed: ArrayLike,
    heading_err: ArrayLike,
    d_lane: ArrayLike,
    v_ref: ArrayLike,
    *,
    kappa_ref: float,
    r1: float,
    params: PlannerParams,
    d_arc: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Eq. 9, vectorised: the lane-keeping attraction of hypothetical ego states.

    Parameters
    ----------
    arc_remaining_ref : array_like of shape (...)
        Remaining arc to the goal along the reference path, ``s_goal - s`` [m]
        (see :func:`goal_arc_remaining`).
    d : array_like of shape (...)
        Lateral offset of the ego [m].
    speed : array_like of shape (...)
        The speed compared with the lane's reference speed [m/s] (the trigger passes
        ``params.desired_speed_mps``).
    heading_err : array_like of shape (...)
        Heading relative to the road [rad].
    d_lane, v_ref : array_like of shape (...)
        The lane reference X_ref: centre offset [m] and reference speed [m/s].
    kappa_ref : float
        Reference-path curvature at the ego [1/m].
    r1 : float
        Reference radius R1 [m].
    params : PlannerParams
        Uses alpha, beta, w_lat, w_speed, w_heading.
    d_arc : array_like of shape (...), optional
        Lateral offset along which the remaining arc is measured, ``(s_goal - s)(1 - kappa
        d_arc)`` [m]; default ``d`` (the vehicle's own offset). The scene API passes the
        lane's centre offset for a lane other than the ego's.

    Returns
    -------
    ndarray of shape (...)
        U_a [-].
    """
    if not r1 > 0.0:
        raise ValueError(f"r1 must be > 0, got {r1!r}")
    if d_arc is None:
        d_arc = d
    rem, d, d_arc, speed, psi_e, d_lane, v_ref = (
        np.asarray(a, dtype=np.float64) for a in (arc_remaining_ref, d, d_arc, speed,
                                                  heading_err, d_lane, v_ref))
    return np.asarray(_attraction(rem, d, d_arc, speed, psi_e, d_lane, v_ref, kappa_ref, r1,
                                  params), dtype=np.float64)


def repulsion_gamma(v_ego: ArrayLike, v_front: ArrayLike, params: PlannerParams):
    """Eq. 12: gamma = gamma0 (1 + a v_ego / v_safe + b v_front / v_safe), speeds >= 0 [-]."""
    return _gamma(_NUMPY, np.asarray(v_ego, float), np.asarray(v_front, float), params)


def repulsion_sigma(v_ego: ArrayLike, v_front: ArrayLike, params: PlannerParams):
    """Eq. 13: sigma = sigma0 (1 + lambda max(v_ego, v_front) / v_safe), speeds >= 0 [m]."""
    return _sigma(_NUMPY, np.asarray(v_ego, float), np.asarray(v_front, float), params)


def repulsion(
    dist_sq: ArrayLike,
    gap_s: ArrayLike,
    v_ego: ArrayLike,
    v_front: ArrayLike,
    *,
    r1: float,
    params: PlannerParams,
) -> NDArray[np.float64]:
    """Eq. 10, vectorised: the front vehicle's repulsion.

    Parameters
    ----------
    dist_sq : array_like of shape (...)
        Squared Euclidean distance between the global centres [m^2].
    gap_s : array_like of shape (...)
        ``s_front - s_ego`` between the centres [m]; the angular gap is ``gap_s / r1``,
        floored at ``params.min_gap_angle_deg``.
    v_ego, v_front : array_like of shape (...)
        Speeds [m/s].
    r1 : float
        Reference radius [m].
    params : PlannerParams

    Returns
    -------
    ndarray of shape (...)
        U_b [-].
    """
    if not r1 > 0.0:
        raise ValueError(f"r1 must be > 0, got {r1!r}")
    gamma, _, _, _, ratio, expo = _repulsion_parts(
        _NUMPY, np.asarray(dist_sq, float), np.asarray(gap_s, float),
        np.asarray(v_ego, float), np.asarray(v_front, float), r1, params,
    )
    return np.asarray(gamma * ratio * expo, dtype=float)


def repulsion_gradient(
    dx: ArrayLike,
    dy: ArrayLike,
    gap_s: ArrayLike,
    v_ego: ArrayLike,
    v_front: ArrayLike,
    tangent: ArrayLike,
    *,
    metric: ArrayLike,
    r1: float,
    params: PlannerParams,
) -> NDArray[np.float64]:
    """Gradient of U_b (eq. 10) with respect to the ego's global position; eq. 11 is its negative.

    gamma and sigma depend on speeds only and are held. The gap angle depends on the position
    through the projection s(x, y): ``d(gap_angle)/d(x, y) = -t_hat / (r1 (1 - kappa d))``;
    where the gap is at its floor that derivative is 0.

    Parameters
    ----------
    dx, dy : array_like of shape (...)
        ``x_ego - x_front``, ``y_ego - y_front`` [m].
    gap_s, v_ego, v_front : array_like of shape (...)
        As in :func:`repulsion`.
    tangent : array_like of shape (..., 2)
        Unit road tangent at the ego, t_hat.
    metric : array_like of shape (...)
        ``1 - kappa d`` at the ego (floored at 1e-3) [-].
    r1 : float
        Reference radius [m].

    Returns
    -------
    ndarray of shape (..., 2)
        dU_b/dx, dU_b/dy [1/m].
    """
    if not r1 > 0.0:
        raise ValueError(f"r1 must be > 0, got {r1!r}")
    dx = np.asarray(dx, float)
    dy = np.asarray(dy, float)
    t = np.asarray(tangent, float)
    if t.shape[-1:] != (2,):
        raise ValueError(f"tangent must have shape (..., 2), got {t.shape}")
    gamma, sigma, gap_raw, gap, ratio, expo = _repulsion_parts(
        _NUMPY, dx * dx + dy * dy, np.asarray(gap_s, float), np.asarray(v_ego, float),
        np.asarray(v_front, float), r1, params,
    )
    active = gap_raw > math.radians(params.min_gap_angle_deg)
    m = np.maximum(np.asarray(metric, float), _MIN_METRIC)
    # d(ratio)/d(gap) * d(gap)/dp = (-dth / gap^2) * (-t / (r1 m))
    dratio = np.where(active, math.radians(params.delta_theta_deg) / (gap * gap * r1 * m), 0.0)
    inv_s2 = 1.0 / (sigma * sigma)
    gx = gamma * expo * (dratio * t[..., 0] - ratio * dx * inv_s2)
    gy = gamma * expo * (dratio * t[..., 1] - ratio * dy * inv_s2)
    return np.stack(np.broadcast_arrays(gx, gy), axis=-1)


def lane_change_field(
    v_ego: ArrayLike,
    v_lead: ArrayLike,
    v_fol: ArrayLike,
    lead_centre_gap: ArrayLike,
    follow_centre_gap: ArrayLike,
    len_ego: ArrayLike,
    len_lead: ArrayLike,
    len_fol: ArrayLike,
    *,
    r1: float,
    params: PlannerParams,
) -> NDArray[np.float64]:
    """Eq. 14, vectorised: U_c for a target gap between a leader and a follower.

    Parameters
    ----------
    v_ego, v_lead, v_fol : array_like of shape (...)
        Speeds [m/s].
    lead_centre_gap, follow_centre_gap : array_like of shape (...)
        ``s_lead - s_ego`` and ``s_ego - s_fol`` between centres [m].
    len_ego, len_lead, len_fol : array_like of shape (...)
        Vehicle lengths [m].
    r1 : float
        Reference radius [m].

    Returns
    -------
    ndarray of shape (...)
        U_c [-].
    """
    if not r1 > 0.0:
        raise ValueError(f"r1 must be > 0, got {r1!r}")
    v_e, v_l, v_f, lead_cg, fol_cg, len_e, len_l, len_f = (
        np.asarray(a, dtype=np.float64) for a in (v_ego, v_lead, v_fol, lead_centre_gap,
                                                  follow_centre_gap, len_ego, len_lead, len_fol))
    return np.asarray(_lane_change_parts(_NUMPY, v_e, v_l, v_f, lead_cg, fol_cg, len_e, len_l,
                                         len_f, r1, params)[0], dtype=np.float64)


# --------------------------------------------------------------------------------------------
# scene (scalar) API
# --------------------------------------------------------------------------------------------


def adjacent_lanes(scene: Scene) -> tuple[int, ...]:
    """The lanes next to the ego's that exist, left (higher index) first."""
    lane = scene.ego.lane
    n = len(scene.road.lane_offsets)
    return tuple(k for k in (lane + 1, lane - 1) if 0 <= k < n)


def lane_preference_key(lane: int, value: float) -> tuple[float, int]:
    """Sort key of lanes by a field value; a tie goes to the left lane (the passing side)."""
    return (value, -lane)


def _lane_leader(scene: Scene, lane: int) -> Agent | None:
    if lane == scene.ego.lane:
        return scene.front
    return scene.adjacent_leaders.get(lane)


def _lane_ref_speed_scene(scene: Scene, lane: int, p: PlannerParams) -> float:
    leader = _lane_leader(scene, lane)
    if leader is None:
        return p.desired_speed_mps
    ego = scene.ego
    cg = leader.frenet.s - ego.frenet.s
    bumper = cg - 0.5 * (leader.state.length + ego.state.length)
    return _lane_ref_speed(
        _MATH, cg, bumper, leader.state.speed, p.desired_speed_mps, p.lane_horizon_m
    )


def lane_reference(scene: Scene, lane: int, params: PlannerParams) -> tuple[float, float]:
    """X_ref of a lane at the ego's s: (centre offset d_lane [m], reference speed v_ref [m/s])."""
    _check_lane(scene.road, lane)
    return scene.road.lane_offsets[lane], _lane_ref_speed_scene(scene, lane, params)


def _ego_goal_and_heading(scene: Scene) -> tuple[float, float]:
    road = scene.road
    f = scene.ego.frenet
    rem = _goal_remaining(_MATH, f.s, road.goal_s, road.length, road.closed)
    psi_e = _heading_error(_MATH, f.s_dot, f.d_dot, scene.ref_curvature, f.d)
    return rem, psi_e


def _attraction_lane(scene: Scene, lane: int, p: PlannerParams, rem: float, psi_e: float):
    d = scene.ego.frenet.d
    d_lane = scene.road.lane_offsets[lane]
    return _attraction(
        rem,
        d,
        d if lane == scene.ego.lane else d_lane,
        p.desired_speed_mps,
        psi_e,
        d_lane,
        _lane_ref_speed_scene(scene, lane, p),
        scene.ref_curvature,
        scene.road.r1,
        p,
    )


def attraction_for_lane(scene: Scene, lane: int, params: PlannerParams) -> float:
    """Eq. 9 for the ego's state against lane ``lane``'s reference X_ref.

    The same ego state (d, heading error) is compared with each lane's reference; the speed
    term is ``w_speed (v_des - v_ref_lane)^2`` (the lane's achievable speed against the speed
    the ego wants). The remaining arc is measured along the ego's own offset d in its own lane
    and along the lane's centre offset in any other lane (the path it would drive there).

    Returns
    -------
    float
        U_a [-].
    """
    _check(scene.road)
    _check_lane(scene.road, lane)
    rem, psi_e = _ego_goal_and_heading(scene)
    return float(_attraction_lane(scene, lane, params, rem, psi_e))


def _front_repulsion(scene: Scene, p: PlannerParams) -> float:
    front = scene.front
    if front is None:
        return 0.0
    ego = scene.ego
    dx = ego.state.x - front.state.x
    dy = ego.state.y - front.state.y
    gamma, _, _, _, ratio, expo = _repulsion_parts(
        _MATH, dx * dx + dy * dy, front.frenet.s - ego.frenet.s, ego.state.speed,
        front.state.speed, scene.road.r1, p,
    )
    return gamma * ratio * expo


def front_repulsion(scene: Scene, params: PlannerParams) -> float:
    """Eq. 10 for the scene's front vehicle (0 when there is none) [-]."""
    _check(scene.road)
    return float(_front_repulsion(scene, params))


def repulsive_force(
    scene: Scene, params: PlannerParams, tangent: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Eq. 11: F = -grad U_b at the ego's global position.

    Parameters
    ----------
    scene : Scene
    params : PlannerParams
    tangent : array_like of shape (2,), optional
        Unit road tangent at the ego. By default the ego heading minus its heading error
        relative to the road (eq. 7).

    Returns
    -------
    ndarray of shape (2,)
        [1/m]; zero when there is no front vehicle.
    """
    _check(scene.road)
    front = scene.front
    if front is None:
        return np.zeros(2)
    ego = scene.ego
    if tangent is None:
        _, psi_e = _ego_goal_and_heading(scene)
        psi_road = ego.state.heading - psi_e
        tangent = (math.cos(psi_road), math.sin(psi_road))
    grad = repulsion_gradient(
        ego.state.x - front.state.x,
        ego.state.y - front.state.y,
        front.frenet.s - ego.frenet.s,
        ego.state.speed,
        front.state.speed,
        tangent,
        metric=1.0 - scene.ref_curvature * ego.frenet.d,
        r1=scene.road.r1,
        params=params,
    )
    return -grad


def _virtual_or_real(scene: Scene, target_lane: int, p: PlannerParams):
    """Leader and follower of the target gap as (speed, centre gap, length) triples."""
    ego = scene.ego
    s = ego.frenet.s
    le = ego.state.length
    lead = scene.adjacent_leaders.get(target_lane)
    fol = scene.adjacent_followers.get(target_lane)
    if lead is None:
        lead_t = (p.desired_speed_mps, p.virtual_gap_m + le, le)
    else:
        lead_t = (lead.state.speed, lead.frenet.s - s, lead.state.length)
    if fol is None:
        fol_t = (ego.state.speed, p.virtual_gap_m + le, le)
    else:
        fol_t = (fol.state.speed, s - fol.frenet.s, fol.state.length)
    return lead_t, fol_t


def _lane_change_risk(scene: Scene, target_lane: int, p: PlannerParams) -> LaneChangeRisk:
    (v_lead, lead_cg, len_lead), (v_fol, fol_cg, len_fol) = _virtual_or_real(
        scene, target_lane, p
    )
    ego = scene.ego
    parts = _lane_change_parts(
        _MATH, ego.state.speed, v_lead, v_fol, lead_cg, fol_cg, ego.state.length, len_lead,
        len_fol, scene.road.r1, p,
    )
    u_c, phi, lg, fg, lreq, freq, ratio, num, den = parts
    return LaneChangeRisk(
        u_c=float(u_c), phi=float(phi), lead_gap_m=float(lg), follow_gap_m=float(fg),
        lead_gap_required_m=float(lreq), follow_gap_required_m=float(freq),
        ratio=float(ratio), numerator_mps=float(num), denominator_mps=float(den),
    )


def lane_change_risk(scene: Scene, target_lane: int, params: PlannerParams) -> LaneChangeRisk:
    """Eq. 14 and Phi for a change into ``target_lane``.

    adj = the target-lane leader, rear = the target-lane follower (``scene.adjacent_leaders``
    and ``scene.adjacent_followers``). A missing leader stands ``virtual_gap_m`` (bumper to
    bumper) ahead of the ego at ``desired_speed_mps``; a missing follower stands
    ``virtual_gap_m`` behind at the ego's speed; both have the ego's length.
    """
    _check(scene.road)
    _check_lane(scene.road, target_lane, "target_lane")
    if target_lane == scene.ego.lane:
        raise ValueError(f"target_lane must differ from the ego's lane {scene.ego.lane}")
    return _lane_change_risk(scene, target_lane, params)


class SceneFields:
    """The fields of one scene with the road checked once: the trigger's fast path.

    ``attraction(lane)`` is :func:`attraction_for_lane`, ``front_repulsion()``
    :func:`front_repulsion` and ``lane_change_risk(lane)`` :func:`lane_change_risk` (without
    their per-call checks of the road and the lane).
    """

    def __init__(self, scene: Scene, params: PlannerParams) -> None:
        _check(scene.road)
        self.scene = scene
        self.params = params
        self._rem, self._psi_e = _ego_goal_and_heading(scene)

    def attraction(self, lane: int) -> float:
        """Eq. 9 against lane ``lane``'s reference [-]."""
        return float(_attraction_lane(self.scene, lane, self.params, self._rem, self._psi_e))

    def front_repulsion(self) -> float:
        """Eq. 10 for the front vehicle (0 when there is none) [-]."""
        return float(_front_repulsion(self.scene, self.params))

    def lane_change_risk(self, lane: int) -> LaneChangeRisk:
        """Eq. 14 and Phi for a change into ``lane``."""
        return _lane_change_risk(self.scene, lane, self.params)


def best_adjacent_lane(scene: Scene, params: PlannerParams) -> int | None:
    """The adjacent lane with the lowest U_a + U_c (ties: the left lane); None if none exists."""
    _check(scene.road)
    lanes = adjacent_lanes(scene)
    if not lanes:
        return None
    rem, psi_e = _ego_goal_and_heading(scene)
    return min(
        lanes,
        key=lambda k: lane_preference_key(
            k,
            _attraction_lane(scene, k, params, rem, psi_e)
            + _lane_change_risk(scene, k, params).u_c,
        ),
    )


def total_field(scene: Scene, params: PlannerParams, target_lane: int | None = None) -> float:
    """U_total = U_a(current lane) + U_b + U_c(target lane) [-].

    ``target_lane`` defaults to :func:`best_adjacent_lane`; without an adjacent lane U_c = 0.
    """
    _check(scene.road)
    if target_lane is None:
        target_lane = best_adjacent_lane(scene, params)
    rem, psi_e = _ego_goal_and_heading(scene)
    u = _attraction_lane(scene, scene.ego.lane, params, rem, psi_e) + _front_repulsion(
        scene, params
    )
    if target_lane is not None:
        _check_lane(scene.road, target_lane, "target_lane")
        u += _lane_change_risk(scene, target_lane, params).u_c
    return float(u)


# --------------------------------------------------------------------------------------------
# eq. 25: the rate of the total field
# --------------------------------------------------------------------------------------------


def _propagate_agent(agent: Agent, tau: float, to_global: ToGlobal | None) -> Agent:
    f = agent.frenet
    st = agent.state
    half = 0.5 * tau * tau
    s = f.s + f.s_dot * tau + f.s_ddot * half
    d = f.d + f.d_dot * tau + f.d_ddot * half
    frenet = replace(f, s=s, d=d, s_dot=f.s_dot + f.s_ddot * tau, d_dot=f.d_dot + f.d_ddot * tau)
    if to_global is None:
        c, sn = math.cos(st.heading), math.sin(st.heading)
        ax = st.accel * c - st.speed * st.yaw_rate * sn
        ay = st.accel * sn + st.speed * st.yaw_rate * c
        x = st.x + st.speed * c * tau + ax * half
        y = st.y + st.speed * sn * tau + ay * half
    else:
        xy = np.asarray(to_global(np.array([s]), np.array([d])), dtype=float).reshape(-1)
        x, y = float(xy[0]), float(xy[1])
    state = replace(
        st, x=x, y=y, heading=st.heading + st.yaw_rate * tau, speed=st.speed + st.accel * tau
    )
    return replace(agent, state=state, frenet=frenet)


def propagate_scene(scene: Scene, tau: float, to_global: ToGlobal | None = None) -> Scene:
    """Every vehicle of the scene moved by ``tau`` seconds along its own kinematics.

    Frenet: constant s_ddot, d_ddot. Speed: constant accel; heading: constant yaw rate.
    Global position: ``to_global(s, d)`` when given (arrays of shape (1,) -> (1, 2)), else the
    second-order Taylor step of the velocity vector (v cos psi, v sin psi). The neighbours keep
    their roles (front, rear, leaders, followers); the road and ``ref_curvature`` are held.

    Parameters
    ----------
    scene : Scene
    tau : float
        Time step, may be negative [s].
    to_global : callable, optional
        ``(s, d) -> (M, 2)`` global positions [m].

    Returns
    -------
    Scene
    """
    if not math.isfinite(tau):
        raise ValueError(f"tau must be finite, got {tau!r}")

    def move(a: Agent | None) -> Agent | None:
        return None if a is None else _propagate_agent(a, tau, to_global)

    return replace(
        scene,
        time=scene.time + tau,
        ego=_propagate_agent(scene.ego, tau, to_global),
        front=move(scene.front),
        rear=move(scene.rear),
        adjacent_leaders={k: move(a) for k, a in scene.adjacent_leaders.items()},
        adjacent_followers={k: move(a) for k, a in scene.adjacent_followers.items()},
    )


def total_field_rate(
    scene: Scene,
    params: PlannerParams,
    target_lane: int | None = None,
    dt: float = 0.01,
    to_global: ToGlobal | None = None,
) -> float:
    """Eq. 25: dU_total/dt = dU/dt|explicit + sum_i dU/dX_i X_i_dot.

    The fields have no explicit time dependence (the first term is 0). The sum is the
    derivative of U_total along the scene's kinematics, taken as the central difference
    ``(U(t + dt) - U(t - dt)) / (2 dt)`` of :func:`propagate_scene`. The target lane is chosen
    once, at t.

    Parameters
    ----------
    scene : Scene
    params : PlannerParams
    target_lane : int, optional
        Lane of the U_c term (default :func:`best_adjacent_lane` at t).
    dt : float
        Half-step of the central difference [s], > 0.
    to_global : callable, optional
        Passed to :func:`propagate_scene`.

    Returns
    -------
    float
        dU_total/dt [1/s].
    """
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")
    _check(scene.road)
    if target_lane is None:
        target_lane = best_adjacent_lane(scene, params)
    u_plus = total_field(propagate_scene(scene, dt, to_global), params, target_lane)
    u_minus = total_field(propagate_scene(scene, -dt, to_global), params, target_lane)
    return (u_plus - u_minus) / (2.0 * dt)


# --------------------------------------------------------------------------------------------
# grid maps for figures
# --------------------------------------------------------------------------------------------


def _chord_dist_sq(s, d, s_other: float, d_other: float, kappa: float):
    """Squared distance of (s, d) points to one point, on the local circle of curvature kappa.

    ``(d - d_o)^2 + (1 - kappa d)(1 - kappa d_o) (ds sinc(kappa ds / 2))^2``: exact on a circle
    of constant curvature, the straight-road distance at kappa = 0.
    """
    ds = s - s_other
    chord = ds * np.sinc(kappa * ds / (2.0 * math.pi))
    dd = d - d_other
    return dd * dd + (1.0 - kappa * d) * (1.0 - kappa * d_other) * chord * chord


def _attraction_map(scene: Scene, p: PlannerParams, s_1d: FloatArray, S: FloatArray,
                    D: FloatArray) -> tuple[NDArray[np.intp], FloatArray]:
    """U_a over the mesh: each point against the reference of its nearest lane (and that
    lane's leader ahead of the point's s); (the lane index per point, U_a)."""
    road = scene.road
    ego = scene.ego
    offsets = np.asarray(road.lane_offsets, dtype=float)
    lane_idx = np.argmin(np.abs(D[..., None] - offsets), axis=-1)  # (nd, ns)
    n_lanes = offsets.size
    leaders = [_lane_leader(scene, k) for k in range(n_lanes)]
    has = np.array([a is not None for a in leaders])
    lead_s = np.array([a.frenet.s if a is not None else 0.0 for a in leaders])
    lead_len = np.array([a.state.length if a is not None else 0.0 for a in leaders])
    lead_v = np.array([a.state.speed if a is not None else 0.0 for a in leaders])
    cg = lead_s[:, None] - s_1d[None, :]  # (n_lanes, ns)
    cg = np.where(has[:, None], cg, -1.0)  # no leader: never limits
    bumper = cg - 0.5 * (lead_len[:, None] + ego.state.length)
    v_ref = _lane_ref_speed(_NUMPY, cg, bumper, lead_v[:, None], p.desired_speed_mps,
                            p.lane_horizon_m)
    v_ref_pt = v_ref[lane_idx, np.arange(s_1d.size)[None, :]]
    rem = _goal_remaining(_NUMPY, S, road.goal_s, road.length, road.closed)
    _, psi_e = _ego_goal_and_heading(scene)
    u_a = _attraction(rem, D, D, p.desired_speed_mps, psi_e, offsets[lane_idx], v_ref_pt,
                      scene.ref_curvature, road.r1, p)
    return lane_idx, u_a


def _repulsion_map(scene: Scene, p: PlannerParams, S: FloatArray, D: FloatArray,
                   to_global: ToGlobal | None) -> FloatArray:
    """U_b over the mesh from the scene's front vehicle (0 without one)."""
    front = scene.front
    if front is None:
        return np.zeros_like(S)
    if to_global is None:
        dist_sq = _chord_dist_sq(S, D, front.frenet.s, front.frenet.d, scene.ref_curvature)
    else:
        xy = np.asarray(to_global(S.ravel(), D.ravel()), dtype=float)
        if xy.shape != (S.size, 2):
            raise ValueError(f"to_global must return shape ({S.size}, 2), got {xy.shape}")
        dx = xy[:, 0] - front.state.x
        dy = xy[:, 1] - front.state.y
        dist_sq = (dx * dx + dy * dy).reshape(S.shape)
    gamma, _, _, _, ratio, expo = _repulsion_parts(
        _NUMPY, dist_sq, front.frenet.s - S, scene.ego.state.speed, front.state.speed,
        scene.road.r1, p,
    )
    return gamma * ratio * expo


def _risk_map(scene: Scene, p: PlannerParams, S: FloatArray, target_lane: int) -> FloatArray:
    """U_c over the mesh: the target gap measured from each point's s (not its d)."""
    ego = scene.ego
    _check_lane(scene.road, target_lane, "target_lane")
    (v_lead, lead_cg, len_lead), (v_fol, fol_cg, len_fol) = _virtual_or_real(
        scene, target_lane, p
    )
    # the real neighbours stay put: shift their centre gaps by the point's s offset
    shift = S - ego.frenet.s
    has_lead = scene.adjacent_leaders.get(target_lane) is not None
    has_fol = scene.adjacent_followers.get(target_lane) is not None
    lead_cg_pt = lead_cg - shift if has_lead else np.full_like(S, lead_cg)
    fol_cg_pt = fol_cg + shift if has_fol else np.full_like(S, fol_cg)
    u_c = _lane_change_parts(
        _NUMPY, ego.state.speed, v_lead, v_fol, lead_cg_pt, fol_cg_pt, ego.state.length,
        len_lead, len_fol, scene.road.r1, p,
    )[0]
    return np.broadcast_to(u_c, S.shape).astype(float)


def field_maps(
    scene: Scene,
    params: PlannerParams,
    s_grid: ArrayLike,
    d_grid: ArrayLike,
    *,
    target_lane: int | None = None,
    to_global: ToGlobal | None = None,
) -> dict[str, NDArray[np.float64]]:
    """U_a, U_b, U_c and U_total over a grid of hypothetical ego positions (s, d).

    The ego keeps its speed, length and heading error; the other vehicles stay where they are.
    U_a at a point uses the reference of the lane whose centre is nearest to its d (and that
    lane's leader, ahead of the point's s within the horizon); U_b uses the scene's front
    vehicle; U_c uses ``target_lane`` (default :func:`best_adjacent_lane`) and the scene's
    leader and follower there, with the gaps measured from the point's s (U_c does not
    depend on d). The Euclidean distance of U_b is ``to_global`` when given, else the chord
    on the local circle of curvature ``scene.ref_curvature`` (exact on the ring).

    Parameters
    ----------
    scene : Scene
    params : PlannerParams
    s_grid : array_like of shape (ns,)
        Arc lengths [m] (absolute, unwrapped like the scene's neighbours).
    d_grid : array_like of shape (nd,)
        Lateral offsets [m].
    target_lane : int, optional
    to_global : callable, optional
        ``(s, d) -> (M, 2)`` global positions [m] of M points.

    Returns
    -------
    dict of str to ndarray of shape (nd, ns)
        ``"s"``, ``"d"`` (the mesh), ``"U_a"``, ``"U_b"``, ``"U_c"``, ``"U_total"``,
        ``"lane"`` (the lane index used by U_a, as float).
    """
    _check(scene.road)
    p = params
    s_1d = np.asarray(s_grid, dtype=float)
    d_1d = np.asarray(d_grid, dtype=float)
    if s_1d.ndim != 1 or s_1d.size == 0:
        raise ValueError(f"s_grid must be a non-empty 1-D array, got shape {s_1d.shape}")
    if d_1d.ndim != 1 or d_1d.size == 0:
        raise ValueError(f"d_grid must be a non-empty 1-D array, got shape {d_1d.shape}")
    S, D = np.meshgrid(s_1d, d_1d)  # (nd, ns)
    lane_idx, u_a = _attraction_map(scene, p, s_1d, S, D)
    u_b = _repulsion_map(scene, p, S, D, to_global)
    if target_lane is None:
        target_lane = best_adjacent_lane(scene, p)
    u_c = np.zeros_like(S) if target_lane is None else _risk_map(scene, p, S, target_lane)
    return {
        "s": S,
        "d": D,
        "U_a": np.asarray(u_a, dtype=float),
        "U_b": np.asarray(u_b, dtype=float),
        "U_c": u_c,
        "U_total": u_a + u_b + u_c,
        "lane": lane_idx.astype(float),
    }
