"""The lane-change planner: quintic candidates (eqs. 15-17) chosen by IPSO (eqs. 19-23) under the
dynamics limits (eq. 18) and the cost of eq. 22, with a keep-lane fallback.

Decision variables (one particle): ``[T_lc, v_end, r]``, the lane-change duration [s] in
``[lc_duration_min_s, lc_duration_max_s]``, the end speed along the reference [m/s] in
``[max(0, v0 - lc_end_speed_delta_mps), min(max_speed_mps, max(v0, desired_speed_mps))]`` and
the speed-ramp delay ``r`` in ``[0, lc_speed_delay_max]`` (:data:`DECISION_VARIABLES`).

Candidate trajectory (time from the plan start, the ego's geometric centre):

- lateral quintic ``d(t)``: ``d(0), d_dot(0), d_ddot(0)`` of the ego, ``d(T) =
  lane_offsets[target]``, ``d_dot(T) = d_ddot(T) = 0``;
  with ``lateral_profile = "arc"`` (experimental, numpy kernel only) the quintic is one in
  ``sigma = (s - s0) / (s(T) - s0)`` instead, the same boundary values converted by the chain
  rule (:func:`arc_lateral_boundary`): the path then has one shape whatever the speed along it;
- longitudinal quintic ``s(t)`` of :func:`afep_sumo.core.quintic.longitudinal_boundary`:
  ``s(T) = s0 + (s_dot0 (1 + r) + v_end (1 - r)) T / 2 + s_ddot0 T^2 / 12``, ``s_dot(T) =
  v_end``, ``s_ddot(T) = 0`` (``r = 0``: a quartic; a larger ``r`` holds the speed back early and
  changes it late, so the ego can stay behind the PV while it still overlaps its lane);

Cost (eq. 22 and the departures of issue 10) ``J = sum_i cost_w_i J_i + J6 + J7``:
``J1 = |s(T) - s0 - v_ref T| / x_te_max``: the terminal position ``x_te`` read as its error
against the reference trajectory of U_a (eq. 9) in the target lane, which moves at that lane's
reference speed ``v_ref`` (:func:`afep_sumo.core.fields.lane_reference`), normalised by
``x_te_max = max_speed_mps * lc_duration_max_s``; ``s(T)`` is the planned one, its
``s_ddot0 T^2 / 12`` included. Read literally, ``max(x_te)/x_te_max`` rewards the shortest
distance, that is the slowest manoeuvre. ``J2 = max|a_y| / a_y_max``, ``J3 = max_t |psi_dot| /
psi_dot_max(t)`` (the yaw-rate limit depends on the speed, so the ratio is taken per sample),
``J4 = max|beta| / beta_max``, ``J5 = max|delta_ref| / delta_max``. J2-J5 all fall as T grows,
so the literal J puts T on its upper bound: ``J6 = cost_w_duration T / lc_duration_scale_s``
wants a brisk change (T becomes the shortest the limits allow, :meth:`LaneChangeProblem.
shortest_duration`), and ``J7 = cost_w_speed |v_end - v_ref| / max(v_ref, 1)`` tracks the speed.

Constraints ``G`` (feasible where <= 0), in :attr:`LaneChangeProblem.constraint_names` order:
the four eq. 18 margins of :func:`afep_sumo.core.dynamics.limit_margins`; ``accel_max`` /
``accel_min`` (tangential acceleration within ``[accel_min_mps2, accel_max_mps2]``);
``speed_max`` (ground speed <= ``max_speed_mps``); ``speed_min`` (no reversing, ``s_dot >= 0``);
and one safety constraint ``gap[<vid>]`` per predicted neighbour. Neighbours (front, rear, the
adjacent lanes' leaders and followers and every other observed vehicle, ``scene.others``) are
predicted at constant ``s_dot`` (a faster follower yielding, see ``follower_yield_decel_mps2``,
and the one in the ego's own lane braking as a car follower of the ego,
``rear_follow_decel_mps2``; a vehicle behind pulling out into the target lane, or into a
lane the ego reaches into, accelerating at ``merging_accel_mps2``: :func:`_predict`),
laterally anywhere in their band (:func:`_lateral_band`: own offset, lane centre, and the
centre of the lane they merge into),
``d_j`` the band's middle. While a neighbour shares the ego's lateral space, ``|d_ego - d_j| <
(w_ego + w_j)/2 + lateral_clearance + band / 2``, the bumper gap along the neighbour's lane
centre, ``|s_j - s_ego| (1 - kappa_0 d_j) - (l_ego + l_j)/2`` (``kappa_0`` the reference
curvature at the ego), must stay at least ``safety_gap_m + safety_time_gap_s * v_behind``
(``v_behind`` the ground speed of whichever is behind, fixed by the order at the plan start),
plus the planning buffer ``plan_gap_buffer_m + plan_gap_growth_mps t`` for a new plan
(:func:`plan_conflicts`, the re-check of a plan being followed, leaves the buffer out). The gap
margin is ``(required - gap) / (safety_gap_m + safety_time_gap_s max(v_ego, v_j, 1 m/s))``
(ground speeds at the plan start), clipped below at -1 (-1 also when never laterally shared).
Neighbours that cannot come near within ``lc_duration_max_s`` (bounding the ego's speed by ``1.2
max(v0, v_end_max)``) or whose lane is laterally far from the manoeuvre are dropped.

The optimiser sees the dynamics and acceleration limits tightened by ``limit_tightening``
(2 % by default) because it checks ``plan_samples`` samples only; the chosen plan is then
verified on the dense output trajectory (``sample_dt_s``) against the untightened limits, and
a plan that fails there is replaced by the plan being replaced (when it still holds) or the
fallback.

Fallback (:func:`keep_lane_plan`): a lateral quintic back to the centre of the ego's current
lane over ``lc_duration_max_s`` and IDM car following (``idm_*`` params) of the predicted
front vehicle, integrated with piecewise-constant acceleration.

The hot path (:meth:`LaneChangeProblem.cost`) evaluates the whole swarm with one matrix product
(the Hermite basis of :class:`afep_sumo.core.quintic.QuinticBasis` times powers of ``T``,
``v_end`` and ``r``, :func:`_powers`) that gives, per sample, the Frenet profiles,
``1 - kappa d`` or the index into the curvature table, and for every neighbour the part of its
gap margin that is linear in ``s`` and ``T`` and its scaled lateral offset (all precomputed
once per problem, ``LaneChangeProblem._prepare_fast_path``); every per-sample quantity goes into one
``(rows, n_samples, n)`` array (contiguous rows for the ufuncs), which is transposed once and
reduced with a single ``max``; the monotone maps (``atan``) are applied after the reduction. The
steering relative to the road uses ``atan a - atan b = atan((a - b) / (1 + a b))``, exact while
``|wheelbase kappa| < ~8`` (any sharper candidate already violates the side-slip limit).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from afep_sumo.core import dynamics as dyn
from afep_sumo.core import quintic
from afep_sumo.core.fields import lane_reference
from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.ipso import OptimiseResult, OptimiseStatus
from afep_sumo.core.ipso_kernel import optimise_problem
from afep_sumo.core.params import IdmForm, PlannerParams
from afep_sumo.core.scene import Agent, Scene

__all__ = [
    "BASE_CONSTRAINTS",
    "LaneChangeProblem",
    "expected_duration",
    "shift_travel",
    "Plan",
    "Trajectory",
    "keep_lane_plan",
    "LaneChangeSearch",
    "plan_conflicts",
    "plan_lane_change",
    "search_lane_change",
]

FloatArray = NDArray[np.float64]

#: The decision variables of a lane change, the columns of a particle.
DECISION_VARIABLES: tuple[str, ...] = ("T_lc", "v_end", "ramp_delay")

BASE_CONSTRAINTS: tuple[str, ...] = dyn.LIMIT_NAMES + (
    "accel_max", "accel_min", "speed_max", "speed_min",
)
_N_BASE = len(BASE_CONSTRAINTS)
#: The rows of :meth:`LaneChangeProblem.cost` (and the columns of its ``G``), by name: the
#: per-sample quantity whose maximum each constraint bounds. The gap rows follow, one per
#: neighbour.
(_ROW_LAT_ACCEL, _ROW_YAW, _ROW_SLIP, _ROW_STEER, _ROW_ACCEL, _ROW_DECEL, _ROW_SPEED,
 _ROW_REVERSE) = range(_N_BASE)
#: The dense re-check of a chosen plan accepts a safety-gap shortfall up to this fraction of the
#: required gap (the optimiser works on plan_samples points and settles on its constraint
#: boundary; between the points the gap may dip a little below; more than this is refused).
DENSE_GAP_TOLERANCE = 0.2
#: how far [m] the body's side may reach over the road's edge in a plan (the dense check)
ROAD_EDGE_TOLERANCE_M = 0.05
_KAPPA_TABLE_DS = 0.25  # spacing of the reference-curvature table [m]
_CONST_KAPPA_RTOL = 1e-4  # a curvature table this flat (relative) is treated as constant


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Trajectory:
    """Time-stamped samples of a plan (all arrays of shape (N,)).

    ``t`` is absolute [s] (from ``scene.time``); ``s, d`` Frenet [m]; ``x, y`` global position
    of the geometric centre [m]; ``heading`` [rad]; ``speed`` [m/s]; ``accel`` tangential
    [m/s^2]; ``curvature`` [1/m]; ``yaw_rate`` [rad/s]; ``slip``, ``steer_abs``,
    ``steer_manoeuvre`` [rad]; ``lat_accel`` [m/s^2]; ``lat_jerk`` [m/s^3].
    """

    t: FloatArray
    s: FloatArray
    d: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    speed: FloatArray
    accel: FloatArray
    curvature: FloatArray
    yaw_rate: FloatArray
    slip: FloatArray
    steer_abs: FloatArray
    steer_manoeuvre: FloatArray
    lat_accel: FloatArray
    lat_jerk: FloatArray


class PlanKind(StrEnum):
    """What a plan does."""

    LANE_CHANGE = "lane_change"  # into the target lane (the IPSO's trajectory)
    KEEP_LANE = "keep_lane"  # back to the lane centre, IDM along the lane
    FALLBACK = "fallback"  # keep lane because no lane change was found (``Plan.reason``)


@dataclass(frozen=True)
class Plan:
    """A planned trajectory: a lane change, lane keeping, or the keep-lane fallback.

    Attributes
    ----------
    kind : PlanKind
        What the plan does (a fallback keeps the lane as KEEP_LANE does).
    target_lane : int
        The lane the plan ends in.
    t0 : float
        Plan start (``scene.time``) [s].
    duration : float
        Lateral manoeuvre time ``T`` [s] (lane change: ``T_lc``; keep lane: the return time).
    horizon : float
        Time covered by :attr:`trajectory` [s].
    reason : str
        Why the fallback was taken ("" for a lane change).
    optimiser : OptimiseResult or None
        The IPSO result behind the plan (also kept when it failed and the fallback was used).
    lat_coeffs : ndarray of shape (6,)
        Lateral quintic ``d(t - t0)`` (eq. 15, ``t_s = 0``).
    lon_coeffs : ndarray of shape (6,) or None
        Longitudinal quintic ``s(t - t0)``; None for keep-lane plans (IDM profile instead).
    lon_knots : ndarray of shape (4, N) or None
        Keep-lane plans: rows ``t - t0, s, s_dot, s_ddot`` at the knots; the acceleration is
        constant between knots, so ``s`` is piecewise quadratic.
    trajectory : Trajectory
        Samples of the plan.
    path : ReferencePath
        The reference the Frenet coordinates refer to.
    """

    kind: PlanKind
    target_lane: int
    t0: float
    duration: float
    horizon: float
    reason: str
    optimiser: OptimiseResult | None
    lat_coeffs: FloatArray
    lon_coeffs: FloatArray | None
    lon_knots: FloatArray | None
    trajectory: Trajectory
    path: ReferencePath = field(repr=False, compare=False)
    #: Lane change: the shortest duration the limits allow at the plan's speeds [s] (NaN
    #: for keep-lane plans), and the decision variables that sit on a bound of their box.
    shortest_duration: float = math.nan
    on_bound: tuple[str, ...] = ()
    #: ``lateral_profile = "arc"``: the road travel ``s(T) - s(0)`` [m] of the change, and
    #: :attr:`lat_coeffs` are then the quintic in ``sigma = (s - s(0)) / lat_span`` (NaN: in t)
    lat_span: float = math.nan

    @property
    def fallback(self) -> bool:
        """True for the safe fallback (a keep-lane plan taken for want of a lane change)."""
        return self.kind is PlanKind.FALLBACK

    @property
    def end_speed(self) -> float:
        """``s_dot`` at the end of the lateral manoeuvre (lane change: ``v_end``) [m/s]."""
        return float(self._lon(np.array([self.duration]))[1][0])

    def _lon(self, tr: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        if self.lon_coeffs is not None:
            T = self.duration
            tc = np.minimum(tr, T)
            s, sd, sdd, _ = quintic.evaluate(self.lon_coeffs, tc)
            s, sd, sdd = s[0], sd[0], sdd[0]
            after = tr > T
            s = np.where(after, s + sd * (tr - T), s)
            return s, sd, np.where(after, 0.0, sdd)
        kt, ks, kv, ka = self.lon_knots  # type: ignore[misc]
        i = np.clip(np.searchsorted(kt, tr, side="right") - 1, 0, kt.size - 1)
        tau = tr - kt[i]
        last = i == kt.size - 1
        a = np.where(last, 0.0, ka[i])
        return ks[i] + kv[i] * tau + 0.5 * a * tau * tau, kv[i] + a * tau, a

    def lateral_at(self, t: float) -> tuple[float, float, float]:
        """``(d, d_dot, d_ddot)`` of the plan at absolute time ``t`` (held after the end)."""
        tr = max(t - self.t0, 0.0)
        if tr >= self.duration:
            end = 1.0 if self.lat_span == self.lat_span else self.duration
            return quintic.evaluate_at(self.lat_coeffs, end)[0], 0.0, 0.0
        if self.lat_span == self.lat_span:  # arc form
            assert self.lon_coeffs is not None
            s, sd, sdd = quintic.evaluate_at(self.lon_coeffs, tr)
            return _arc_lateral_at(self.lat_coeffs, self.lat_span,
                                   s - float(self.lon_coeffs[0]), sd, sdd)
        return quintic.evaluate_at(self.lat_coeffs, tr)

    def frenet_at(self, t: float) -> tuple[float, float, float, float, float, float]:
        """Road-frame state of the plan at absolute time ``t``:
        ``(s, s_dot, s_ddot, d, d_dot, d_ddot)`` [m, m/s, m/s^2].

        After the lateral manoeuvre ``d`` holds the end offset; after the end of the
        longitudinal profile ``s`` continues at the end speed.
        """
        tr = max(t - self.t0, 0.0)
        T = self.duration
        lon = self.lon_coeffs
        if lon is not None:
            s, sd, sdd = quintic.evaluate_at(lon, min(tr, T))
        else:
            s_a, sd_a, sdd_a = self._lon(np.array([tr]))
            s, sd, sdd = float(s_a[0]), float(sd_a[0]), float(sdd_a[0])
        if self.lat_span == self.lat_span:  # arc form (a lane change: lon is set)
            assert lon is not None
            d, dd, ddd = ((quintic.evaluate_at(self.lat_coeffs, 1.0)[0], 0.0, 0.0) if tr >= T
                          else _arc_lateral_at(self.lat_coeffs, self.lat_span,
                                               s - float(lon[0]), sd, sdd))
        else:
            d, dd, ddd = quintic.evaluate_at(self.lat_coeffs, min(tr, T))
            if tr > T:
                dd = ddd = 0.0
        if lon is not None and tr > T:
            s, sdd = s + sd * (tr - T), 0.0
        return s, sd, sdd, d, dd, ddd

    def pose_at(self, t: float) -> tuple[float, float, float, float, float]:
        """Exact pose of the plan at absolute time ``t`` (see :meth:`frenet_at`).

        Parameters
        ----------
        t : float
            Absolute time [s], ``>= t0``.

        Returns
        -------
        x, y : float
            Global position of the geometric centre [m].
        heading : float
            Direction of travel [rad].
        speed : float
            Ground speed [m/s].
        accel : float
            Tangential acceleration [m/s^2].
        """
        return self.state_at(t)[0]

    def state_at(self, t: float) -> tuple[tuple[float, float, float, float, float],
                                          tuple[float, float, float, float, float, float]]:
        """:meth:`pose_at` and :meth:`frenet_at` of absolute time ``t`` from one evaluation of
        the plan: ``((x, y, heading, speed, accel), (s, s_dot, s_ddot, d, d_dot, d_ddot))``
        (the controller follows a plan with both every step)."""
        if not math.isfinite(t) or t < self.t0 - 1e-9:
            raise ValueError(f"t must be finite and >= t0 = {self.t0}, got {t!r}")
        frenet = self.frenet_at(t)
        s, sd, sdd, d, dd, ddd = frenet
        xp, yp, psi, kr = self.path.frame_at(s)
        om = 1.0 - kr * d
        u = sd * om
        u_dot = sdd * om - kr * sd * dd
        v = math.hypot(u, dd)
        acc = (u * u_dot + dd * ddd) / v if v > 1e-9 else sdd
        heading = psi + math.atan2(dd, u) if v > 1e-3 else psi  # standstill: the road's
        heading = math.atan2(math.sin(heading), math.cos(heading))
        return (xp - d * math.sin(psi), yp + d * math.cos(psi), heading, v, acc), frenet


# ----------------------------------------------------------------------------- helpers
#: below this start speed [m/s] the arc form's start rates (d_dot0 / s_dot0) use this speed
ARC_V_MIN_MPS = 0.5


def arc_min_span(d0: float, d1: float) -> float:
    """The shortest road travel [m] an arc-form change from ``d0`` to ``d1`` may have: the
    shift, and at least 1 m. Below it the candidate is refused (its steering row): a
    change that barely travels (a stopped ego, ``v_end = 0``) would keep ``sigma`` near 0 at
    every sample, so no limit would see its sideways motion, and its end state would put the
    ego on ``d1`` at once."""
    return max(abs(d1 - d0), 1.0)


def _arc_lateral_at(c: FloatArray, span: float, s_rel: float, sd: float,
                    sdd: float) -> tuple[float, float, float]:
    """``(d, d_dot, d_ddot)`` of the arc form at road travel ``s_rel`` with rates ``sd, sdd``."""
    sig = s_rel / span
    d, d1, d2 = quintic.evaluate_at(c, sig)
    w = sd / span
    return d, d1 * w, d2 * w * w + d1 * sdd / span


def arc_lateral_boundary(lat_state: tuple[float, float, float], d_end: float, v0: float,
                         a0: float, span: FloatArray) -> FloatArray:
    """The boundary vectors (K, 6) in ``sigma`` of arc-form quintics starting in
    ``lat_state = (d, d_dot, d_ddot)`` at ``s_dot = v0``, ``s_ddot = a0`` and ending at rest on
    ``d_end`` after the road travel ``span`` (K,): ``d' = d_dot S / v``,
    ``d'' = (d_ddot - d_dot a / v) (S / v)^2``."""
    d0, dd0, ddd0 = lat_state
    v = max(v0, ARC_V_MIN_MPS)
    S = np.asarray(span, dtype=float)
    b = np.zeros((S.size, 6))
    b[:, 0] = d0
    b[:, 1] = dd0 * S / v
    b[:, 2] = (ddd0 - dd0 * a0 / v) * (S / v) ** 2
    b[:, 3] = d_end
    return b


def arc_lateral_profiles(c: FloatArray, span: FloatArray, s_rel: FloatArray, sd: FloatArray,
                         sdd: FloatArray, sddd: FloatArray | None = None
                         ) -> tuple[FloatArray, ...]:
    """``d, d_dot, d_ddot`` (and ``d_dddot`` when ``sddd`` is given) of arc-form quintics ``c``
    (K, 6) with spans (K,) along longitudinal profiles of shape (n, K)."""
    d, d1, d2, d3 = (q.T for q in quintic.evaluate(c, (s_rel / span).T))
    w = sd / span
    dd = d1 * w
    ddd = d2 * w * w + d1 * (sdd / span)
    if sddd is None:
        return d, dd, ddd
    return d, dd, ddd, d3 * w ** 3 + 3.0 * d2 * w * (sdd / span) + d1 * (sddd / span)


def _neighbours(scene: Scene) -> list[Agent]:
    """Front, rear, every adjacent lane's leader and follower and every other observed vehicle
    (``scene.others``: a vehicle alongside may be none of the named ones), without duplicates."""
    out: list[Agent] = []
    seen: set[object] = set()
    cands = [scene.front, scene.rear, *scene.adjacent_leaders.values(),
             *scene.adjacent_followers.values(), *scene.others]
    for a in cands:
        if a is None:
            continue
        key: object = a.vid if a.vid else id(a)
        if key in seen:
            continue
        seen.add(key)
        out.append(a)
    return out


def shift_travel(shift_m: float, params: PlannerParams) -> float:
    """The travel [m] of a lateral shift whose quintic just meets the manoeuvre-steering limit:
    a quintic over a length X peaks at 5.7735 shift / X^2 of path curvature, so ``X =
    sqrt(5.7735 shift wheelbase / tan(delta_max))`` (37 m for 3 m at 2 deg), whatever the
    speed."""
    p = params
    return math.sqrt(5.7735 * max(shift_m, 1e-3) * p.wheelbase_m
                     / math.tan(math.radians(max(p.delta_max_deg, 1e-3))))


def expected_duration(shift_m: float, speed_mps: float, params: PlannerParams) -> float:
    """The duration [s] of that shift at constant speed, ``T = X / v`` (:func:`shift_travel`),
    clipped to ``[lc_duration_min_s, lc_duration_max_s]``."""
    p = params
    travel = shift_travel(shift_m, p)
    return min(max(travel / max(speed_mps, 0.5), p.lc_duration_min_s), p.lc_duration_max_s)


def _lateral_band(scene: Scene, a: Agent) -> tuple[float, float]:
    """The offsets ``[lo, hi]`` [m] a neighbour's centre may take over a plan: its lane centre
    and its own offset (a vehicle off centre, a van drifting over the line), and the centre of
    the lane it is merging into (``Agent.merging_into``) from the moment it starts."""
    offsets = scene.road.lane_offsets
    d = float(a.frenet.d)
    lo = hi = d
    for lane in a.lanes():
        if isinstance(lane, (int, np.integer)) and 0 <= lane < len(offsets):
            lo, hi = min(lo, float(offsets[lane])), max(hi, float(offsets[lane]))
    return lo, hi


class _Prediction(NamedTuple):
    """How the planner predicts one neighbour over a plan (see the module docstring)."""

    dj: float  # middle of its lateral band [m]
    thr: float  # laterally shared while |d_ego - dj| < thr [m]
    fj: float  # arc-length factor 1 - kappa_0 dj on its path [-]
    ahead: bool  # ahead of the ego at the plan start
    vj: float  # s_dot [m/s]
    vj_ground: float  # ground speed, clipped at 0 [m/s]
    b_j: float  # predicted yield of a follower faster than the ego [m/s^2]
    norm: float  # scale of its gap margin [m]


def _overlaps_lane(scene: Scene, lane: int) -> bool:
    """Whether the ego's body reaches into ``lane`` (its centre within half a lane and half
    its width of that lane's centre)."""
    offsets = scene.road.lane_offsets
    if not 0 <= lane < len(offsets):
        return False
    reach = 0.5 * (scene.road.lane_width + scene.ego.state.width)
    return abs(float(scene.ego.frenet.d) - float(offsets[lane])) < reach


def _predict(scene: Scene, a: Agent, v0: float, t_yield: float, params: PlannerParams,
             lateral_clearance_m: float, target_lane: int) -> _Prediction:
    """Neighbour ``a`` as the safety constraints see it: constant ``s_dot``, laterally anywhere
    in its band, and, behind the ego and faster, yielding at up to
    ``follower_yield_decel_mps2``, not below the ego's present speed ``v0`` within the
    manoeuvre's expected duration ``t_yield`` (in the ego's own lane at least as hard as a car
    follower of the ego needs, ``rear_follow_decel_mps2``); behind the ego and changing itself
    into the target lane or a lane the ego's body reaches into (``Agent.merging_into``),
    accelerating at ``merging_accel_mps2`` instead."""
    p = params
    ego = scene.ego
    lo_j, hi_j = _lateral_band(scene, a)
    dj = 0.5 * (lo_j + hi_j)
    fj = 1.0 - float(scene.ref_curvature) * dj  # arc-length factor on its path
    # half its width, not its turned reach (Agent.lateral_reach): the band already covers a
    # merging vehicle's way over, and SUMO steps a vehicle's heading by up to 8 deg when it
    # starts a change, so a turned reach made held plans fail at their next check (measured:
    # docs/paper_mapping.md, lane keeping's row)
    thr = 0.5 * (ego.state.width + a.state.width) + lateral_clearance_m + 0.5 * (hi_j - lo_j)
    ahead = float(a.frenet.s) - float(ego.frenet.s) >= 0.0
    vj = float(a.frenet.s_dot)
    vj_ground = max(float(a.state.speed), 0.0)
    if ahead:
        b_j = 0.0
    elif a.merging_into is not None and a.merging_into != a.lane and (
            a.merging_into == target_lane or _overlaps_lane(scene, a.merging_into)):
        # a vehicle behind that is changing into the ego's target lane, or into a lane the
        # ego's body reaches into (an aborted change on its way back), does not yield: it is
        # pulling out to pass, accelerating
        b_j = -p.merging_accel_mps2
    else:
        closing = max(vj - v0, 0.0)
        b_j = min(p.follower_yield_decel_mps2, closing / t_yield)
        if a.lane == ego.lane and p.rear_follow_decel_mps2 > 0.0:
            # the follower in the ego's own lane follows the ego: it brakes to the ego's speed
            # within the gap it has beyond the required one (at least 1 m)
            gap0 = (abs(float(a.frenet.s) - float(ego.frenet.s)) * fj
                    - 0.5 * (ego.state.length + a.state.length))
            room = max(gap0 - p.safety_gap_m - p.safety_time_gap_s * vj_ground, 1.0)
            b_j = max(b_j, min(closing * closing / (2.0 * room), p.rear_follow_decel_mps2))
    norm = max(p.safety_gap_m + p.safety_time_gap_s
               * max(max(float(ego.state.speed), 0.0), vj_ground, 1.0), 1e-6)
    return _Prediction(dj, thr, fj, ahead, vj, vj_ground, b_j, norm)


def _finite(name: str, *vals: float) -> None:
    for v in vals:
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v!r}")


def _check_lane(scene: Scene, lane: int, name: str) -> None:
    n = len(scene.road.lane_offsets)
    if not isinstance(lane, (int, np.integer)) or isinstance(lane, bool) or not 0 <= lane < n:
        raise ValueError(f"{name} must be a lane index in [0, {n - 1}], got {lane!r}")


def _profiles_to_trajectory(
    t_abs: FloatArray,
    s: FloatArray, sd: FloatArray, sdd: FloatArray, sddd: FloatArray,
    d: FloatArray, dd: FloatArray, ddd: FloatArray, dddd: FloatArray,
    path: ReferencePath, params: PlannerParams,
) -> tuple[Trajectory, dyn.DynamicsProfile]:
    kr = path.curvature(s)
    prof = dyn.frenet_dynamics(sd, sdd, sddd, d, dd, ddd, dddd, kr, params)
    xy = path.to_global(s, d)
    heading = np.unwrap(path.frenet_heading_to_global(s, d, sd, dd))
    traj = Trajectory(
        t=t_abs, s=s, d=d, x=xy[:, 0], y=xy[:, 1], heading=heading, speed=prof.speed,
        accel=prof.accel, curvature=prof.curvature, yaw_rate=prof.yaw_rate, slip=prof.slip,
        steer_abs=prof.steer_abs, steer_manoeuvre=prof.steer_manoeuvre,
        lat_accel=prof.lat_accel, lat_jerk=prof.lat_jerk,
    )
    return traj, prof


def _time_grid(horizon: float, dt: float) -> FloatArray:
    n = max(math.ceil(horizon / dt - 1e-9), 1)
    return np.linspace(0.0, horizon, n + 1)


def _check_problem(scene: Scene, target_lane: int, p: PlannerParams, limit_tightening: float,
                   lateral_clearance_m: float) -> None:
    """ValueError for an input :class:`LaneChangeProblem` cannot work with."""
    _check_lane(scene, target_lane, "target_lane")
    # target_lane may equal scene.ego.lane: a replan after the ego has crossed the lane
    # boundary finishes the change into the lane it is now nearest to.
    if not (0.0 <= limit_tightening < 0.5):
        raise ValueError(f"limit_tightening must be in [0, 0.5), got {limit_tightening!r}")
    if not (math.isfinite(lateral_clearance_m) and lateral_clearance_m >= 0):
        raise ValueError(f"lateral_clearance_m must be >= 0, got {lateral_clearance_m!r}")
    t_min, t_max = p.lc_duration_min_s, p.lc_duration_max_s
    if not (math.isfinite(t_min) and math.isfinite(t_max) and 0 < t_min <= t_max):
        raise ValueError("lc_duration_min_s and lc_duration_max_s must satisfy "
                         f"0 < min <= max, got {t_min!r}, {t_max!r}")
    if not (isinstance(p.plan_samples, int) and p.plan_samples >= 3):
        raise ValueError(f"plan_samples must be an integer >= 3, got {p.plan_samples!r}")
    fr = scene.ego.frenet
    _finite("ego Frenet state", fr.s, fr.d, fr.s_dot, fr.d_dot, fr.s_ddot, fr.d_ddot)
    if not (math.isfinite(p.lc_speed_delay_max) and 0.0 <= p.lc_speed_delay_max < 1.0):
        raise ValueError("lc_speed_delay_max must be in [0, 1), got "
                         f"{p.lc_speed_delay_max!r}")
    if not (p.accel_max_mps2 > 0 > p.accel_min_mps2):
        raise ValueError("accel_min_mps2 < 0 < accel_max_mps2 is required, got "
                         f"{p.accel_min_mps2!r}, {p.accel_max_mps2!r}")
    if not p.max_speed_mps > 0:
        raise ValueError(f"max_speed_mps must be > 0, got {p.max_speed_mps!r}")
    if not p.lc_duration_scale_s > 0:
        raise ValueError(f"lc_duration_scale_s must be > 0, got {p.lc_duration_scale_s!r}")


# ----------------------------------------------------------------------------- the problem
N_POWERS = 14  # columns of :func:`_powers`


def _powers(X: FloatArray) -> FloatArray:
    """The (14, K) columns ``T^-2, T^-1, 1, T, T^2, v T^-1, v, v T, r T^-1, r, r T, r v T^-1,
    r v, r v T`` of candidates ``[T, v, r]`` (``r`` the speed-ramp delay; 0 when ``X`` has two
    columns): every profile of a candidate is a fixed matrix times these."""
    pc = np.empty((N_POWERS, X.shape[0]))
    T = X[:, 0]
    np.divide(1.0, T, out=pc[1])
    np.multiply(pc[1], pc[1], out=pc[0])
    pc[2] = 1.0
    pc[3] = T
    np.multiply(T, T, out=pc[4])
    np.multiply(X[:, 1], pc[1:4], out=pc[5:8])
    if X.shape[1] > 2:
        np.multiply(X[:, 2], pc[1:4], out=pc[8:11])
        np.multiply(X[:, 2], pc[5:8], out=pc[11:14])
    else:
        pc[8:] = 0.0
    return pc


class LaneChangeProblem:
    """The lane-change optimisation problem of one decision instant (see module docstring).

    Parameters
    ----------
    scene : Scene
        The decision instant (ego and predicted neighbours).
    target_lane : int
        Lane index to change into (the ego's own lane when finishing a change).
    path : ReferencePath
        The reference of the scene's Frenet coordinates.
    params : PlannerParams
    limit_tightening : float
        Fraction by which the optimiser tightens the eq. 18 and acceleration limits, in [0, 0.5).
    lateral_clearance_m : float
        Added to the half widths in the lateral-overlap test [m].
    v_floor_mps : float
        ``eps`` of the yaw-rate limit ``mu g / max(v, eps)`` [m/s].

    Attributes
    ----------
    lower, upper : ndarray of shape (2,)
        Bounds of ``[T_lc, v_end]``.
    constraint_names : tuple of str
        Names of the columns of ``G``.
    """

    def __init__(
        self,
        scene: Scene,
        target_lane: int,
        path: ReferencePath,
        params: PlannerParams,
        *,
        limit_tightening: float = 0.02,
        lateral_clearance_m: float = 0.3,
        v_floor_mps: float = 0.1,
    ) -> None:
        p = params
        _check_problem(scene, target_lane, p, limit_tightening, lateral_clearance_m)
        fr = scene.ego.frenet
        self.scene = scene
        self.path = path
        self.params = p
        self.target_lane = int(target_lane)
        self.s0 = float(fr.s)
        self.v0 = float(fr.s_dot)
        self.a0 = float(fr.s_ddot)
        self.d0 = float(fr.d)
        self.d1 = float(scene.road.lane_offsets[target_lane])
        self.lat_state = (self.d0, float(fr.d_dot), float(fr.d_ddot))
        self._arc = p.lateral_profile == "arc"
        self.v_floor = float(v_floor_mps)
        self._set_box()
        self._set_basis(p.plan_samples)
        self._set_curvature_table()
        keep = 1.0 - limit_tightening
        lim = dyn.limits(p)
        self._set_limits(lim, keep)
        self._set_neighbours(lateral_clearance_m)
        self._set_rows(lim, keep)
        self._set_objective(keep)
        self._prepare_fast_path()

    def _set_box(self) -> None:
        """Bounds of the decision variables ``[T_lc, v_end, r]``."""
        p = self.params
        v_lo = max(0.0, self.v0 - p.lc_end_speed_delta_mps)
        # the end speed may rise to the desired speed whatever v0 is (not above it: lane
        # keeping would brake back to it right after the change)
        v_hi = min(p.max_speed_mps, max(self.v0, p.desired_speed_mps))
        v_lo = min(v_lo, v_hi)  # v0 above max speed + delta: the box shrinks to one speed
        self.lower = np.array([p.lc_duration_min_s, v_lo, 0.0])
        self.upper = np.array([p.lc_duration_max_s, v_hi, p.lc_speed_delay_max])

    def resampled(self, n_samples: int) -> LaneChangeProblem:
        """This problem on a grid of ``n_samples`` samples (the dense check's): the same
        arrays as a problem built anew with ``plan_samples = n_samples``, but only what
        depends on the grid is built again (the basis, the neighbours' slopes, the fast
        path); the box, the curvature table, the limits, the neighbour predictions, the rows
        and the objective are this problem's. :attr:`params` stays this problem's."""
        fine = copy.copy(self)
        fine._set_basis(n_samples)
        if fine.n_neighbours:
            fine._set_neighbour_grid()
        fine._prepare_fast_path()
        return fine

    def _set_basis(self, n_samples: int) -> None:
        """The quintic basis on a grid of ``n_samples`` and the (14, 3 * 2 * n) matrix giving
        ``d, d_dot, d_ddot, s - s0, s_dot, s_ddot`` from the powers of a candidate."""
        basis = quintic.QuinticBasis.on_grid(n_samples)
        self.basis = basis
        n = basis.n_samples
        self.n_samples = n
        H = basis.table  # (4, 6, n)
        B = np.zeros((N_POWERS, 6, n))
        d0, d1, v0, a0 = self.d0, self.d1, self.v0, self.a0
        dd0, ddd0 = self.lat_state[1], self.lat_state[2]
        for r in range(3):
            # columns 0..4 <-> T^-2..T^2 (index p + 2); 5..7 <-> v T^-1, v, v T (index 6 + p);
            # 8..10 <-> r T^-1, r, r T (index 9 + p); 11..13 <-> r v T^-1, r v, r v T
            B[2 - r, r] += d0 * H[r, 0] + d1 * H[r, 3]
            B[3 - r, r] += dd0 * H[r, 1]
            B[4 - r, r] += ddd0 * H[r, 2]
            # s(T) - s0 = v0 T (1 + r) / 2 + v T (1 - r) / 2 + a0 T^2 / 12
            B[3 - r, 3 + r] += v0 * (H[r, 1] + 0.5 * H[r, 3])
            B[4 - r, 3 + r] += a0 * (H[r, 2] + H[r, 3] / 12.0)
            B[7 - r, 3 + r] += 0.5 * H[r, 3] + H[r, 4]
            B[10 - r, 3 + r] += 0.5 * v0 * H[r, 3]
            B[13 - r, 3 + r] -= 0.5 * H[r, 3]
        # Time-major (6 n, 14): profiles come out as (6, n, K), each (n, K) block contiguous,
        # so the later ufuncs run on contiguous memory and reduce over the leading axis.
        self._Bt = np.ascontiguousarray(B.reshape(N_POWERS, 6 * n).T)
        self._tau = basis.tau

    def _set_curvature_table(self) -> None:
        """Reference curvature along the reachable s range (or one value when constant)."""
        s_reach = 1.5 * max(self.v0, self.upper[1], 1.0) * self.params.lc_duration_max_s + 20.0
        self._kt_lo = -10.0
        s_tab = np.arange(self._kt_lo, s_reach + _KAPPA_TABLE_DS, _KAPPA_TABLE_DS)
        k_tab = self.path.curvature(self.s0 + s_tab)
        if float(np.ptp(k_tab)) <= _CONST_KAPPA_RTOL * float(np.max(np.abs(k_tab))) + 1e-12:
            self._kr_const: float | None = float(np.mean(k_tab))
        else:
            self._kr_const = None
        self._k_tab = k_tab
        self._k_dtab = np.append(np.diff(k_tab), 0.0)
        self._k_inv_ds = 1.0 / _KAPPA_TABLE_DS
        self._k_imax = float(k_tab.size - 1) - 1e-9

    def _set_limits(self, lim: dyn.Limits, keep: float) -> None:
        """The eq. 18 limits, tightened by ``keep``, as the scales of the reduced rows."""
        p = self.params
        self._yaw_scale = 1.0 / (lim.yaw_accel * keep)
        self._steer_road = lim.steer_road
        self._wb = p.wheelbase_m
        self._wb2 = p.wheelbase_m**2
        # slip and steer rows: atan of the (already scaled) maxima, over the limit
        self._atan_scale = np.array([[p.lr_m], [1.0 if lim.steer_road else p.wheelbase_m]])
        self._atan_div = 1.0 / np.array([[lim.slip * keep], [lim.steer * keep]])

    def _set_neighbours(self, lateral_clearance_m: float) -> None:
        """The gap constraints: one per neighbour that the manoeuvre can come near, predicted
        at constant s_dot and laterally anywhere in its band (:func:`_predict`)."""
        p = self.params
        scene = self.scene
        ego = scene.ego
        v0, d0, d1 = self.v0, self.d0, self.d1
        t_max = p.lc_duration_max_s
        _finite("scene.ref_curvature", float(scene.ref_curvature))
        half_l_e = 0.5 * ego.state.length
        v_cap = 1.2 * max(v0, self.upper[1])
        d_band = (min(d0, d1), max(d0, d1))
        t_yield = expected_duration(abs(d1 - d0), v0, p)
        names: list[str] = []
        rows = []
        for j, a in enumerate(_neighbours(scene)):
            _finite("neighbour Frenet state", a.frenet.s, a.frenet.s_dot, a.state.speed)
            pr = _predict(scene, a, v0, t_yield, p, lateral_clearance_m, self.target_lane)
            dj, thr, fj, ahead, vj, vj_ground, b_j, norm = pr
            if dj < d_band[0] - thr - 1.0 or dj > d_band[1] + thr + 1.0:
                continue  # laterally out of reach of the manoeuvre
            ds0 = float(a.frenet.s) - self.s0
            hl = half_l_e + 0.5 * a.state.length
            gap0 = abs(ds0) * fj - hl
            if ahead:
                worst = gap0 - max(0.0, v_cap - vj) * fj * t_max
                need = p.safety_gap_m + p.safety_time_gap_s * v_cap
            else:
                worst = gap0 - max(vj, 0.0) * fj * t_max
                need = p.safety_gap_m + p.safety_time_gap_s * vj_ground
            if worst > need:
                continue  # cannot come near within the longest manoeuvre
            sgn = 1.0 if ahead else -1.0
            rows.append((sgn * fj * ds0 - hl, sgn * fj * vj - p.plan_gap_growth_mps, sgn * fj,
                         dj, thr,
                         p.safety_gap_m + p.plan_gap_buffer_m
                         + (0.0 if ahead else p.safety_time_gap_s * vj_ground),
                         p.safety_time_gap_s if ahead else 0.0, 1.0 / norm, vj_ground,
                         0.5 * fj * b_j))
            names.append(f"gap[{a.vid or f'#{j}'}]")
        self.constraint_names: tuple[str, ...] = BASE_CONSTRAINTS + tuple(names)
        self.n_neighbours = nj = len(rows)
        if nj:
            arr = np.array(rows).T[:, :, None]  # (10, J, 1): broadcast as (n, J, K)
            self._g_base = arr[0]
            self._g_vrel = arr[1]
            self._g_c = arr[2]
            self._g_d = arr[3]
            self._g_thr = arr[4]
            self._g_r0 = arr[5]
            self._g_lead = arr[6]
            self._g_inv = arr[7]
            self._g_vj = arr[8]
            self._g_yield = arr[9]
            self._set_neighbour_grid()

    def _set_neighbour_grid(self) -> None:
        """The parts of the gap constraints that depend on the sample grid."""
        self._g_slope = self._g_vrel[None] * self.basis.tau[:, None, None]  # (n, J, 1)
        # between two samples the gap may shrink by up to |v - v_j| dt / 2 more than the
        # samples show: the required gap carries that margin (dt = T / (n - 1))
        self._g_half_dt = 0.5 / (self.n_samples - 1)

    def _set_rows(self, lim: dyn.Limits, keep: float) -> None:
        """Scale and offset mapping each row's maximum to its constraint value (<= 0
        feasible); the rows are named by the ``_ROW_*`` indices."""
        p = self.params
        n_rows = _N_BASE + self.n_neighbours
        scale = np.ones(n_rows)
        off = np.zeros(n_rows)
        scale[_ROW_LAT_ACCEL], off[_ROW_LAT_ACCEL] = 1.0 / (lim.lat_accel * keep), -1.0
        scale[_ROW_YAW], off[_ROW_YAW] = self._yaw_scale, -1.0
        # slip, steer: atan(scaled max) / limit - 1 (in cost)
        off[_ROW_SLIP] = off[_ROW_STEER] = -1.0
        scale[_ROW_ACCEL], off[_ROW_ACCEL] = 1.0 / (p.accel_max_mps2 * keep), -1.0
        scale[_ROW_DECEL], off[_ROW_DECEL] = 1.0 / (-p.accel_min_mps2 * keep), -1.0
        scale[_ROW_SPEED], off[_ROW_SPEED] = 1.0 / p.max_speed_mps, -1.0
        scale[_ROW_REVERSE] = 1.0 / max(p.max_speed_mps, 1.0)
        self._row_scale = scale[:, None]
        self._row_off = off[:, None]
        self._n_rows = n_rows

    def _set_objective(self, keep: float) -> None:
        """Weights of J (see the module docstring): J1, the weighted eq. 18 maxima, the
        duration and end-speed terms."""
        p = self.params
        x_te_max = p.max_speed_mps * p.lc_duration_max_s
        self.x_te_max = x_te_max
        self._j1 = p.cost_w1 / x_te_max
        self.v_ref = float(lane_reference(self.scene, self.target_lane, p)[1])
        self._j_dur = p.cost_w_duration / p.lc_duration_scale_s
        self._j_speed = p.cost_w_speed / max(self.v_ref, 1.0)
        self._wv = keep * np.array([p.cost_w2, p.cost_w3, p.cost_w4, p.cost_w5])
        self._wc = float(self._wv.sum())

    def _prepare_fast_path(self) -> None:
        """Everything :meth:`cost` needs that does not depend on the candidates, once.

        One ``(rows, 8)`` matrix maps the powers of ``T`` and ``v_end`` to, per sample: the
        profiles ``d, d_dot, d_ddot, s_dot, s_ddot``; ``1 - kappa_0 d`` (constant curvature) or
        the curvature-table index ``(s - s0 - s_lo) / ds``; per neighbour the part of the gap
        margin that is linear in ``s`` and ``T`` and the lateral offset ``(d - d_j) / thr_j``.
        """
        n = self.n_samples
        B6 = self._Bt.reshape(6, n, N_POWERS)  # d, d_dot, d_ddot, s - s0, s_dot, s_ddot
        e_one = np.zeros(N_POWERS)
        e_one[2] = 1.0  # the column of pc that is 1
        e_t = np.zeros(N_POWERS)
        e_t[3] = 1.0  # the column of pc that is T
        e_t2 = np.zeros(N_POWERS)
        e_t2[4] = 1.0  # the column of pc that is T^2
        blocks = [B6[0], B6[1], B6[2], B6[4], B6[5]]
        if self._kr_const is not None:
            blocks.append(e_one - self._kr_const * B6[0])
        else:
            blocks.append(B6[3] * self._k_inv_ds - (self._kt_lo * self._k_inv_ds) * e_one)
            # kappa = icpt[i] + idx dtab[i] = tab[i] + (idx - i) dtab[i]
            self._k_icpt = self._k_tab - np.arange(self._k_tab.size) * self._k_dtab
        nj = self.n_neighbours
        if nj:
            # margin_j = inv (lead v + r0 + half_dt T |v - v_j| - (slope T + base - c s))
            inv, c = self._g_inv[:, 0], self._g_c[:, 0]
            lin = ((inv * c)[:, None, None] * B6[3][None]
                   + (inv * (self._g_r0[:, 0] - self._g_base[:, 0]))[:, None, None] * e_one
                   - (inv * self._g_slope[-1, :, 0])[:, None, None]
                   * self._tau[None, :, None] * e_t
                   - (inv * self._g_yield[:, 0])[:, None, None]
                   * (self._tau * self._tau)[None, :, None] * e_t2)
            lat = ((B6[0][None] - self._g_d[:, 0][:, None, None] * e_one)
                   / self._g_thr[:, 0][:, None, None])
            blocks += [lin.reshape(nj * n, N_POWERS), lat.reshape(nj * n, N_POWERS)]
            # rows of [v, T v, T]: inv lead v and inv half_dt T (v - v_j)
            C = np.zeros((2 * nj, 3))
            C[:nj, 0] = inv * self._g_lead[:, 0]
            C[nj:, 1] = inv * self._g_half_dt
            C[nj:, 2] = -inv * self._g_half_dt * self._g_vj[:, 0]
            self._g_vmat = C
        self._Bx = np.ascontiguousarray(np.concatenate(blocks, axis=0))
        # the steering row is reduced without the wheelbase factor: it goes into the atan
        self._atan_scale_x = self._atan_scale.copy()
        if self._steer_road:
            self._atan_scale_x[1, 0] = self._wb
        # J1 = j1 |s(T) - s0 - v_ref T|, s(T) - s0 = v0 T (1 + r)/2 + v T (1 - r)/2 + a0 T^2/12
        self._j1_a0 = self.a0 / 12.0

    # ------------------------------------------------------------------ evaluation
    def profiles(self, X: FloatArray) -> FloatArray:
        """Frenet profiles of a swarm on the sample grid (time-major).

        Parameters
        ----------
        X : ndarray of shape (K, 2)
            ``[T_lc, v_end]`` per candidate.

        Returns
        -------
        ndarray of shape (6, n, K)
            ``d, d_dot, d_ddot, s - s0, s_dot, s_ddot`` at ``t = tau T``: ``out[q, j, k]`` is
            profile q of candidate k at sample j.
        """
        pc = _powers(X)
        out = (self._Bt @ pc).reshape(6, self.n_samples, X.shape[0])
        if self._arc:
            out[0], out[1], out[2] = self._arc_lateral(pc, out[4], out[5])[:3]
        return out

    def cost(self, X: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Eq. 22 objective and the constraint values of a swarm in one pass.

        Parameters
        ----------
        X : ndarray of shape (K, 2)
            ``[T_lc, v_end]`` per candidate (inside the bounds).

        Returns
        -------
        J : ndarray of shape (K,)
        G : ndarray of shape (K, m)
            Columns in :attr:`constraint_names` order; feasible where <= 0.
        """
        k = X.shape[0]
        n = self.n_samples
        pc = _powers(X)
        P = self._Bx @ pc
        short = self._arc_rows(P, pc) if self._arc else None
        # Q[r, j, k]: per-sample quantity r of candidate k (rows contiguous for the ufuncs)
        Q = np.empty((self._n_rows, n, k))
        v = self._limit_rows(Q, P[:6 * n].reshape(6, n, k))
        if self.n_neighbours:
            self._gap_rows(Q, P, v, X[:, 0])
        np.abs(Q[_ROW_LAT_ACCEL:_ROW_STEER + 1], out=Q[_ROW_LAT_ACCEL:_ROW_STEER + 1])
        M = self._row_maxima(Q)
        J = self._objective(X)
        J += self._wv @ M[:_ROW_ACCEL]  # the row offsets -1 cancel the constant sum(wv)
        M += self._row_off
        if short is not None and short.any():
            # too little road for the shift: refused through the steering row (finite, so
            # the swarm still ranks them)
            M[_ROW_STEER, short] = np.maximum(M[_ROW_STEER, short], 1e3)
        if self.n_neighbours:
            np.maximum(M[_N_BASE:], -1.0, out=M[_N_BASE:])  # gap margins: -1 = never shared
        return J, M.T

    def _arc_lateral(self, pc: FloatArray, sd: FloatArray, sdd: FloatArray
                     ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
        """``lateral_profile = "arc"``: ``d, d_dot, d_ddot`` (n, K) of the candidates with the
        powers ``pc`` along their ``s_dot, s_ddot`` (n, K), and the mask of the candidates
        that travel less than :func:`arc_min_span` (evaluated at that span; :meth:`cost`
        refuses them)."""
        n = self.n_samples
        s_rel = self._Bt[3 * n:4 * n] @ pc
        span = np.maximum(s_rel[-1], arc_min_span(self.d0, self.d1))
        b = arc_lateral_boundary(self.lat_state, self.d1, self.v0, self.a0, span)
        d, dd, ddd = arc_lateral_profiles(b @ quintic.HERMITE_COEFFS.T, span, s_rel, sd, sdd)
        return d, dd, ddd, s_rel[-1] < span

    def _arc_rows(self, P: FloatArray, pc: FloatArray) -> NDArray[np.bool_]:
        """``lateral_profile = "arc"``: the rows of ``P`` that hold ``d`` and its rates, and
        those linear in ``d`` (the constant-curvature row, the neighbours' lateral offsets),
        from the quintic in the share of the road travelled (the time form's are linear in
        the powers, these are not). Returns the mask of the candidates that travel less than
        :func:`arc_min_span`, which :meth:`cost` refuses."""
        n = self.n_samples
        d, dd, ddd, short = self._arc_lateral(pc, P[3 * n:4 * n], P[4 * n:5 * n])
        P[:n], P[n:2 * n], P[2 * n:3 * n] = d, dd, ddd
        if self._kr_const is not None:
            P[5 * n:6 * n] = 1.0 - self._kr_const * d
        nj = self.n_neighbours
        if nj:
            o = 6 * n + nj * n
            lat = (d[None] - self._g_d[:, 0][:, None, None]) / self._g_thr[:, 0][:, None, None]
            P[o:o + nj * n] = lat.reshape(nj * n, -1)
        return short

    def _limit_rows(self, Q: FloatArray, B: FloatArray) -> FloatArray:
        """Fill the rows of eq. 18's limits and of the acceleration and speed bounds, per
        sample, from the profiles ``B`` (6, n, K); returns the speed v (n, K)."""
        d, w, wd, sd = B[0], B[1], B[2], B[3]
        if self._kr_const is not None:
            kr: float | FloatArray = self._kr_const
            om = B[5]
        else:
            idx = B[5]
            np.minimum(idx, self._k_imax, out=idx)
            np.maximum(idx, 0.0, out=idx)
            i0 = idx.astype(np.intp)
            kr = self._k_dtab[i0]
            kr *= idx
            kr += self._k_icpt[i0]
            om = kr * d
            np.subtract(1.0, om, out=om)
        UU = B[3:5] * om  # u = s_dot om, s_ddot om
        u = UU[0]
        u_dot = UU[1]
        krsd = kr * sd
        t1 = krsd * w
        u_dot -= t1
        dsq = u * u
        np.multiply(w, w, out=t1)
        dsq += t1
        np.maximum(dsq, 1e-12, out=dsq)
        v = np.sqrt(dsq, out=Q[_ROW_SPEED])
        yaw = np.multiply(u, wd, out=Q[_ROW_YAW])
        np.multiply(w, u_dot, out=t1)
        yaw -= t1
        yaw /= dsq
        yaw += krsd
        kap = np.divide(yaw, v, out=Q[_ROW_SLIP])  # the curvature; the slip by atan below
        np.multiply(v, yaw, out=Q[_ROW_LAT_ACCEL])
        b = np.divide(kr, om, out=dsq)  # the road's curvature at the sample
        # a sample at rest: the road's curvature (dyn.STANDSTILL_MPS)
        np.copyto(kap, b, where=v < dyn.STANDSTILL_MPS)
        if self._steer_road:
            # (atan(wb kap) - atan(wb b)) = atan(wb (kap - b) / (1 + wb^2 kap b)); wb in the atan
            num = np.subtract(kap, b, out=Q[_ROW_STEER])
            den = np.multiply(kap, b, out=t1)
            den *= self._wb2
            den += 1.0
            num /= den
        else:
            Q[_ROW_STEER] = kap
        at = np.multiply(u, u_dot, out=Q[_ROW_ACCEL])
        np.multiply(w, wd, out=t1)
        at += t1
        at /= v
        np.negative(at, out=Q[_ROW_DECEL])
        np.negative(sd, out=Q[_ROW_REVERSE])
        return v

    def _gap_rows(self, Q: FloatArray, P: FloatArray, v: FloatArray, T: FloatArray) -> None:
        """Fill the gap-margin rows: the linear part from ``P``, plus
        ``inv (lead v + half_dt T |v - v_j|)``; -1e3 where not laterally shared."""
        n, k = v.shape
        nj = self.n_neighbours
        nk = n * k
        S = np.empty((3, n, k))
        S[0] = v
        np.multiply(v, T, out=S[1])
        S[2] = T
        AR = self._g_vmat @ S.reshape(3, nk)
        rel = AR[nj:]
        np.abs(rel, out=rel)
        Qs = Q[_N_BASE:].reshape(nj, nk)
        np.add(AR[:nj], rel, out=Qs)
        o = 6 * n
        Qs += P[o:o + nj * n].reshape(nj, nk)
        lat = P[o + nj * n:].reshape(nj, nk)
        np.abs(lat, out=lat)
        np.copyto(Qs, -1e3, where=lat >= 1.0)  # not laterally shared

    def _row_maxima(self, Q: FloatArray) -> FloatArray:
        """Each row's maximum over the samples, scaled (R, K); the slip and steering rows
        through their atan, over their limits."""
        n, R, k = Q.shape[1], Q.shape[0], Q.shape[2]
        # one max over the samples; it is fastest with the samples outermost
        Qt = np.empty((n, R, k))
        np.copyto(Qt, Q.transpose(1, 0, 2))
        M = Qt.max(axis=0)  # (R, K)
        # |psi_dot| max(v, eps) = max(|a_y|, eps |psi_dot|) per sample, so per candidate too.
        np.maximum(M[_ROW_LAT_ACCEL], self.v_floor * M[_ROW_YAW], out=M[_ROW_YAW])
        M *= self._row_scale
        ang = M[_ROW_SLIP:_ROW_STEER + 1]
        ang *= self._atan_scale_x
        np.arctan(ang, out=ang)
        ang *= self._atan_div
        return M

    def _objective(self, X: FloatArray) -> FloatArray:
        """The terms of J that need no samples: J1, the duration and the end-speed terms."""
        T = X[:, 0]
        v = X[:, 1]
        r = X[:, 2] if X.shape[1] > 2 else 0.0
        mean_v = 0.5 * (self.v0 * (1.0 + r) + v * (1.0 - r))
        J = np.abs(T * (mean_v - self.v_ref + self._j1_a0 * T)) * self._j1
        J += self._j_dur * T
        J += self._j_speed * np.abs(v - self.v_ref)
        return J

    def cost_one(self, x: FloatArray) -> tuple[float, FloatArray]:
        """The cost of one candidate ``x`` of shape (2,) or (3,) (reference for tests)."""
        x = np.asarray(x, dtype=float).ravel()
        J, G = self.cost(x.reshape(1, x.size))
        return float(J[0]), G[0]

    def warm_start_for(self, plan: Plan) -> FloatArray:
        """The candidate that continues ``plan`` from this problem's start: the remaining
        duration, its end speed and the ramp delay that puts the end at the plan's own end
        position. When the ego has followed the plan exactly, the continuation's quintics are
        the plan's own (six boundary values fix a quintic)."""
        T = max(plan.t0 + plan.duration - self.scene.time, self.lower[0])
        s_end, v_end = (float(x) for x in plan.frenet_at(plan.t0 + plan.duration)[:2])
        dv = (self.v0 - v_end) * 0.5 * T
        base = self.s0 + 0.5 * (self.v0 + v_end) * T + self._j1_a0 * T * T
        r = (s_end - base) / dv if abs(dv) > 1e-9 else 0.0
        return np.clip(np.array([T, v_end, r]), self.lower, self.upper)

    def shortest_duration(self, x: FloatArray, n_grid: int = 64) -> float:
        """The shortest T in ``[lower T, x[0]]`` for which the candidate with ``x``'s other
        variables meets every limit (eq. 18, acceleration, speed; not the gaps) on the sample
        grid: the duration the limits allow at that speed. ``x[0]`` when none shorter does."""
        x = np.asarray(x, dtype=float).ravel()
        grid = np.linspace(self.lower[0], x[0], n_grid)
        X = np.repeat(x[None, :], n_grid, axis=0)
        X[:, 0] = grid
        G = self.cost(X)[1][:, :_N_BASE]
        ok = np.all(G <= 0.0, axis=1)
        return float(grid[np.argmax(ok)]) if ok.any() else float(x[0])


# ----------------------------------------------------------------------------- planners
def plan_conflicts(plan: Plan, scene: Scene, params: PlannerParams, *,
                   lateral_clearance_m: float = 0.3) -> tuple[str, ...]:
    """The neighbours of ``scene`` that the rest of ``plan`` comes too close to (empty: the plan
    still holds): the re-check of a plan against new predictions without rebuilding anything.

    The plan's own dense trajectory (already verified against the limits) is compared, from
    ``scene.time`` on, with every neighbour predicted as in :class:`LaneChangeProblem`: constant
    ``s_dot``, laterally anywhere in its band, a faster follower yielding; while laterally
    shared the bumper gap must be at least the required gap less the dense check's tolerance
    (``DENSE_GAP_TOLERANCE`` of the gap margin's norm), as for a plan the optimiser returns.
    """
    p = params
    tr = plan.trajectory
    keep = tr.t >= scene.time - 1e-9
    if not keep.any():
        return ()
    tau = tr.t[keep] - scene.time
    s_e, d_e, v_e = tr.s[keep], tr.d[keep], tr.speed[keep]
    ego = scene.ego
    v0 = float(ego.frenet.s_dot)
    shift = abs(float(scene.road.lane_offsets[plan.target_lane]) - float(ego.frenet.d))
    t_yield = expected_duration(max(shift, 1.0), v0, p)
    bad = []
    for a in _neighbours(scene):
        dj, thr, fj, ahead, vj, vj_ground, b_j, norm = _predict(scene, a, v0, t_yield, p,
                                                                lateral_clearance_m,
                                                                plan.target_lane)
        shared = np.abs(d_e - dj) < thr
        if not shared.any():
            continue
        s_j = a.frenet.s + vj * tau - 0.5 * b_j * tau * tau
        gap = (s_j - s_e if ahead else s_e - s_j) * fj - 0.5 * (ego.state.length
                                                                + a.state.length)
        need = p.safety_gap_m + p.safety_time_gap_s * (v_e if ahead else vj_ground)
        if np.any(shared & (gap < need - DENSE_GAP_TOLERANCE * norm)):
            bad.append(a.vid or "?")
    return tuple(bad)


def _violation_reason(names: tuple[str, ...], G: FloatArray) -> str:
    bad = [nm for nm, g in zip(names, G, strict=True) if g > 0.0]
    lim = [nm for nm in bad if not nm.startswith("gap[")]
    gap = [nm for nm in bad if nm.startswith("gap[")]
    parts = []
    if lim:
        parts.append("no candidate meets the limits: " + ", ".join(lim))
    if gap:
        parts.append("target gap closed: " + ", ".join(gap))
    return "; ".join(parts) if parts else "no feasible candidate"


class LaneChangeSearch(NamedTuple):
    """What :func:`search_lane_change` found: the verified lane change, or why there is none."""

    plan: Plan | None  # the lane change; None when no candidate holds
    optimiser: OptimiseResult  # the IPSO result (or the kept warm start) behind it
    reason: str  # why there is no lane change ("" with a plan)


def search_lane_change(
    scene: Scene,
    target_lane: int,
    path: ReferencePath,
    params: PlannerParams,
    rng: np.random.Generator,
    *,
    adaptive: bool = True,
    early_stop: bool = True,
    sample_dt_s: float = 0.1,
    limit_tightening: float = 0.02,
    warm_start: ArrayLike | Plan | None = None,
    reoptimise: bool = True,
) -> LaneChangeSearch:
    """:func:`plan_lane_change` without the fallback: the search and the dense check only,
    for a caller that drives lane keeping itself (the AFEP controller), to which the
    fallback's samples would cost a third of a failed plan and say nothing."""
    if not (math.isfinite(sample_dt_s) and sample_dt_s > 0):
        raise ValueError(f"sample_dt_s must be a finite number > 0, got {sample_dt_s!r}")
    started = time.perf_counter()
    prob = LaneChangeProblem(scene, target_lane, path, params,
                             limit_tightening=limit_tightening)
    kept = (_kept_warm_start(prob, warm_start, limit_tightening, started)
            if warm_start is not None else None)
    res: OptimiseResult | None = kept if kept is not None and not reoptimise else None
    if res is None:
        res = optimise_problem(prob, rng, params, adaptive=adaptive, early_stop=early_stop,
                               kernel=params.kernel)
        if kept is not None and (not res.feasible or kept.cost < res.cost):
            res = replace(res, x=kept.x, cost=kept.cost, feasible=True,
                          constraints=kept.constraints)
    if not res.feasible:
        return LaneChangeSearch(None, res, _violation_reason(prob.constraint_names,
                                                             res.constraints))
    outcome = _verified_plan(scene, target_lane, path, params, prob, res, sample_dt_s)
    if isinstance(outcome, str) and kept is not None and res is not kept:
        # the swarm's candidate fails between its samples: the plan being replaced holds
        res = replace(res, x=kept.x, cost=kept.cost, feasible=True,
                      constraints=kept.constraints)
        outcome = _verified_plan(scene, target_lane, path, params, prob, res, sample_dt_s)
    if isinstance(outcome, str):
        return LaneChangeSearch(None, res, outcome)
    return LaneChangeSearch(outcome, res, "")


def plan_lane_change(
    scene: Scene,
    target_lane: int,
    path: ReferencePath,
    params: PlannerParams,
    rng: np.random.Generator,
    *,
    adaptive: bool = True,
    early_stop: bool = True,
    sample_dt_s: float = 0.1,
    limit_tightening: float = 0.02,
    warm_start: ArrayLike | Plan | None = None,
    reoptimise: bool = True,
    fallback_horizon_s: float | None = None,
) -> Plan:
    """Plan a lane change into ``target_lane`` by IPSO, or return the keep-lane fallback.

    Parameters
    ----------
    scene, target_lane, path, params
        The decision instant, the lane to change into, the reference path, the parameters.
    rng : numpy.random.Generator
        The optimiser's randomness.
    adaptive, early_stop : bool
        IPSO (True) or standard PSO (False); the optimiser's early-stopping rule.
    sample_dt_s, limit_tightening : float
        Spacing of the output trajectory samples [s]; see :class:`LaneChangeProblem`.
    warm_start : Plan or array_like of shape (2,) or (3,), optional
        A candidate ``[T_lc, v_end(, r)]`` known to be good, or the plan being replaced (its
        continuation, :meth:`LaneChangeProblem.warm_start_for`): it is evaluated on the same
        problem, and taken instead of the swarm's best when it is feasible and the swarm's is
        not, or cheaper. The swarm itself is unchanged.
    reoptimise : bool
        With a ``warm_start``: False keeps it without running the swarm when it is still
        feasible (a periodic re-check of a plan whose situation has not changed; the result's
        status is ``KEPT``), and optimises only when it is not.
    fallback_horizon_s : float, optional
        Time covered by the fallback's samples [s] (:func:`keep_lane_plan`'s ``horizon_s``;
        default ``lc_duration_max_s``). A caller that drives lane keeping itself and only needs
        to know that no lane change exists calls :func:`search_lane_change` instead.

    Returns
    -------
    Plan
        A ``LANE_CHANGE`` when a feasible candidate exists and passes the dense check, else
        the ``FALLBACK`` of :func:`keep_lane_plan` with the reason and the optimiser result.
    """
    found = search_lane_change(scene, target_lane, path, params, rng, adaptive=adaptive,
                               early_stop=early_stop, sample_dt_s=sample_dt_s,
                               limit_tightening=limit_tightening, warm_start=warm_start,
                               reoptimise=reoptimise)
    if found.plan is not None:
        return found.plan
    fb = keep_lane_plan(scene, path, params, fallback_horizon_s, sample_dt_s=sample_dt_s,
                        reason=found.reason)
    return replace(fb, optimiser=found.optimiser)


def _kept_warm_start(prob: LaneChangeProblem, warm_start: ArrayLike | Plan,
                     limit_tightening: float, started: float) -> OptimiseResult | None:
    """The warm start as a result (status ``KEPT``) when it is still feasible, else None."""
    if isinstance(warm_start, Plan):
        x0 = prob.warm_start_for(warm_start)
    else:
        w = np.asarray(warm_start, dtype=float).ravel()
        x0 = np.clip(np.append(w, np.zeros(3 - w.size)), prob.lower, prob.upper)
    j0, g0 = prob.cost(x0[None, :])
    # the plan being replaced passed the dense check: hold it to the same gap tolerance,
    # and its limits to the untightened ones it was verified against (its samples now fall
    # elsewhere on the curve, so a plan on the tightened bound would read just over it)
    lim_slack = limit_tightening / (1.0 - limit_tightening) + 1e-9
    slack = np.array([DENSE_GAP_TOLERANCE if nm.startswith("gap[") else
                      (lim_slack if nm in dyn.LIMIT_NAMES + ("accel_max", "accel_min")
                       else 0.0)
                      for nm in prob.constraint_names])
    if not np.all(g0[0] <= slack):
        return None
    return OptimiseResult(x=x0, cost=float(j0[0]), feasible=True, constraints=g0[0],
                          iterations=0, evaluations=1, history=j0.copy(),
                          status=OptimiseStatus.KEPT, elapsed_s=time.perf_counter() - started)


def _verified_plan(scene: Scene, target_lane: int, path: ReferencePath, params: PlannerParams,
                   prob: LaneChangeProblem, res: OptimiseResult,
                   sample_dt_s: float) -> Plan | str:
    """The lane-change plan of candidate ``res.x`` checked on the dense output grid against the
    untightened limits and the safety gaps, or the reason it fails there."""
    T, v_end = float(res.x[0]), float(res.x[1])
    ramp = float(res.x[2]) if res.x.size > 2 else 0.0
    lon = quintic.solve_coefficients(
        0.0, T, quintic.longitudinal_boundary(prob.s0, prob.v0, prob.a0, v_end, T, ramp)[0])
    tr = _time_grid(T, sample_dt_s)
    s, sd, sdd, sddd = (x[0] for x in quintic.evaluate(lon, tr))
    lat_span = math.nan
    if prob._arc:
        lat_span = float(s[-1]) - prob.s0
        if not lat_span >= arc_min_span(prob.d0, prob.d1):
            return f"travels {lat_span:.2f} m, shorter than its shift allows"
        b_arc = arc_lateral_boundary(prob.lat_state, prob.d1, prob.v0, prob.a0,
                                     np.array([lat_span]))
        lat = quintic.solve_coefficients(0.0, 1.0, b_arc[0])
        d, dd, ddd, dddd = (x[:, 0] for x in arc_lateral_profiles(
            lat[None, :], np.array([lat_span]), (s - prob.s0)[:, None], sd[:, None],
            sdd[:, None], sddd[:, None]))
    else:
        b_lat = np.array([prob.d0, prob.lat_state[1], prob.lat_state[2], prob.d1, 0.0, 0.0])
        lat = quintic.solve_coefficients(0.0, T, b_lat)
        d, dd, ddd, dddd = (x[0] for x in quintic.evaluate(lat, tr))
    traj, prof = _profiles_to_trajectory(scene.time + tr, s, sd, sdd, sddd, d, dd, ddd, dddd,
                                         path, params)
    # Dense verification against the untightened limits.
    marg = dyn.limit_margins(prof, params, v_floor_mps=prob.v_floor)
    extra = np.array([
        prof.accel.max() / params.accel_max_mps2 - 1.0,
        prof.accel.min() / params.accel_min_mps2 - 1.0,
        prof.speed.max() / params.max_speed_mps - 1.0,
        -sd.min() / max(params.max_speed_mps, 1.0),
    ])
    dense = np.concatenate([marg, extra])
    if np.any(dense > 1e-9) or not np.all(np.isfinite(dense)):
        bad = [nm for nm, g in zip(BASE_CONSTRAINTS, dense, strict=True) if not g <= 1e-9]
        return "limits violated between samples: " + ", ".join(bad)
    # ... and on the road: a change started while the ego still moves the other way (after an
    # abort) carries that lateral speed on first, and over a long T the quintic overshoots
    offsets, half_lane = scene.road.lane_offsets, 0.5 * scene.road.lane_width
    half_w = 0.5 * float(scene.ego.state.width)
    lo, hi = min(offsets) - half_lane + half_w, max(offsets) + half_lane - half_w
    d_lo, d_hi = float(d.min()), float(d.max())
    if d_lo < lo - ROAD_EDGE_TOLERANCE_M or d_hi > hi + ROAD_EDGE_TOLERANCE_M:
        return (f"leaves the road: d in [{d_lo:.2f}, {d_hi:.2f}] m, the body fits "
                f"[{lo:.2f}, {hi:.2f}]")
    # ... and the safety gaps on the same dense grid (the swarm saw plan_samples points only)
    if prob.n_neighbours:
        fine = prob.resampled(max(params.plan_samples, tr.size))
        g_fine = fine.cost(res.x[None, :])[1][0]
        gaps = [nm for nm, g in zip(fine.constraint_names, g_fine, strict=True)
                if nm.startswith("gap[") and not g <= DENSE_GAP_TOLERANCE]
        if gaps:
            return "gap closes between samples: " + ", ".join(gaps)
    span = prob.upper - prob.lower
    on_bound = tuple(
        f"{name}={'min' if x - lo <= 1e-6 * max(sp, 1.0) else 'max'}"
        for name, x, lo, hi, sp in zip(DECISION_VARIABLES, res.x, prob.lower, prob.upper, span,
                                       strict=False)
        if sp > 0 and (x - lo <= 1e-6 * max(sp, 1.0) or hi - x <= 1e-6 * max(sp, 1.0)))
    return Plan(
        kind=PlanKind.LANE_CHANGE, target_lane=int(target_lane), t0=float(scene.time),
        duration=T, horizon=T, reason="", optimiser=res, lat_coeffs=lat, lon_coeffs=lon,
        lon_knots=None, trajectory=traj, path=path,
        shortest_duration=prob.shortest_duration(res.x), on_bound=on_bound, lat_span=lat_span,
    )


def idm_acceleration(v: float, v_des: float, gap: float, dv: float, p: PlannerParams,
                     a_leader: float = 0.0) -> float:
    """Car-following acceleration [m/s^2] (``gap`` bumper gap [m], ``dv = v - v_leader``
    [m/s], ``a_leader`` the leader's acceleration [m/s^2]): IDM, and where it brakes harder
    than the constant-acceleration heuristic (CAH) needs, the ACC model's blend of the two
    (Kesting, Treiber and Helbing 2010, eq. 2.4), ``(1 - c) a_IDM + c (a_CAH + b tanh((a_IDM
    - a_CAH) / b))`` with the coolness ``c = idm_coolness`` and ``b = idm_decel_mps2``."""
    free = 1.0 - (max(v, 0.0) / max(v_des, 1e-3)) ** p.idm_delta
    if math.isinf(gap):
        return p.idm_accel_mps2 * free
    s_star = p.idm_min_gap_m + max(
        0.0, v * p.idm_time_gap_s + v * dv / (2.0 * math.sqrt(p.idm_accel_mps2 * p.idm_decel_mps2))
    )
    gap = max(gap, 0.1)
    if p.idm_form == IdmForm.IDM_PLUS:
        a_idm = p.idm_accel_mps2 * min(free, 1.0 - (s_star / gap) ** 2)
    else:
        a_idm = p.idm_accel_mps2 * (free - (s_star / gap) ** 2)
    c = p.idm_coolness
    if c <= 0.0:
        return a_idm
    a_cah = _cah_acceleration(max(v, 0.0), max(v - dv, 0.0), gap,
                              min(a_leader, p.idm_accel_mps2))
    if a_idm >= a_cah:
        return a_idm
    b = p.idm_decel_mps2
    return (1.0 - c) * a_idm + c * (a_cah + b * math.tanh((a_idm - a_cah) / b))


def _cah_acceleration(v: float, v_l: float, gap: float, a_l: float) -> float:
    """The constant-acceleration heuristic (Kesting et al. 2010, eq. 2.3): the acceleration
    that avoids a collision if the leader keeps its acceleration ``a_l`` (the effective one,
    at most the ego's own maximum) and the gap [m] ``gap > 0``."""
    if v_l * (v - v_l) <= -2.0 * gap * a_l and v_l * v_l - 2.0 * gap * a_l > 0.0:
        # the leader stops (or is left behind) before the gap closes
        return v * v * a_l / (v_l * v_l - 2.0 * gap * a_l)
    closing = max(v - v_l, 0.0)
    return a_l - closing * closing / (2.0 * gap)


def _idm_profile(scene: Scene, d_lane: float, tr: FloatArray,
                 p: PlannerParams) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Keep lane's longitudinal profile ``(s, s_dot, s_ddot)`` at the times ``tr``: IDM
    behind the front vehicle predicted at constant speed, in metres along the lane centre,
    acceleration clipped to the plan's limits, constant over each step, never reversing."""
    ego = scene.ego
    fr = ego.frenet
    dt = float(tr[1] - tr[0])
    kr0 = float(scene.ref_curvature)
    f = max(1.0 - kr0 * d_lane, 1e-3)
    v_des = min(p.desired_speed_mps, p.max_speed_mps)
    front = scene.front
    # plain floats in the loop (numpy scalars cost about 4x as much per operation); the same
    # operations in the same order, so the same doubles
    n_knots = tr.size
    t_list = tr.tolist()
    s_k, v_k = float(fr.s), float(max(fr.s_dot, 0.0))
    s_list, v_list, a_list = [s_k], [v_k], []
    a_min, a_max = p.accel_min_mps2, p.accel_max_mps2
    if front is not None:
        f_s, f_v = float(front.frenet.s), float(front.frenet.s_dot)
        half_len = 0.5 * (ego.state.length + front.state.length)
        f_vf = f_v * f
    for k in range(n_knots - 1):
        vm = v_k * f
        if front is not None:
            gap = ((f_s + f_v * t_list[k]) - s_k) * f - half_len
            dv = vm - f_vf
        else:
            gap, dv = math.inf, 0.0
        acc = min(max(idm_acceleration(vm, v_des, gap, dv, p), a_min), a_max)
        acc /= f
        if v_k + acc * dt < 0.0:
            acc = -v_k / dt
        a_list.append(acc)
        s_k, v_k = s_k + v_k * dt + 0.5 * acc * dt * dt, v_k + acc * dt
        s_list.append(s_k)
        v_list.append(v_k)
    a_list.append(0.0)
    s = np.array(s_list)
    v = np.array(v_list)
    a = np.array(a_list)
    return s, v, a


def keep_lane_plan(
    scene: Scene,
    path: ReferencePath,
    params: PlannerParams,
    horizon_s: float | None = None,
    *,
    reason: str = "keep lane",
    fallback: bool = True,
    sample_dt_s: float = 0.1,
    return_s: float | None = None,
) -> Plan:
    """The safe fallback: back to the current lane centre, IDM following of the front vehicle.

    Lateral: quintic from the ego's ``d, d_dot, d_ddot`` to the centre of ``scene.ego.lane``
    (at rest) over ``lc_duration_max_s``. Longitudinal: IDM (``idm_*``, desired speed
    ``min(desired_speed_mps, max_speed_mps)``) behind ``scene.front`` predicted at constant
    speed, in metres along the lane centre (arc-length factor ``1 - kappa_0 d_lane``),
    acceleration clipped to ``[accel_min_mps2, accel_max_mps2]``, constant over each
    ``sample_dt_s`` step and never reversing.

    Parameters
    ----------
    scene : Scene
    path : ReferencePath
    params : PlannerParams
    horizon_s : float, optional
        Time covered by the samples [s]; default ``lc_duration_max_s``.
    reason : str
        Stored in the plan.
    fallback : bool
        Stored in the plan (True: this plan replaces a lane change).
    sample_dt_s : float
        Step of the IDM integration and of the samples [s].
    return_s : float, optional
        Duration of the lateral return [s]; default ``lc_duration_max_s`` (gentle). An abort
        of a lane change passes a short one: getting out of the other lane comes first.

    Returns
    -------
    Plan
        ``kind=PlanKind.KEEP_LANE`` (``PlanKind.FALLBACK`` when ``fallback``).
    """
    p = params
    horizon = p.lc_duration_max_s if horizon_s is None else float(horizon_s)
    if not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon_s must be a finite number > 0, got {horizon_s!r}")
    if not (math.isfinite(sample_dt_s) and sample_dt_s > 0):
        raise ValueError(f"sample_dt_s must be a finite number > 0, got {sample_dt_s!r}")
    _check_lane(scene, scene.ego.lane, "scene.ego.lane")
    ego = scene.ego
    fr = ego.frenet
    _finite("ego Frenet state", fr.s, fr.d, fr.s_dot, fr.d_dot, fr.s_ddot, fr.d_ddot)
    T_ret = p.lc_duration_max_s if return_s is None else float(return_s)
    if not (math.isfinite(T_ret) and T_ret > 0):
        raise ValueError(f"return_s must be a finite number > 0, got {return_s!r}")
    d_lane = float(scene.road.lane_offsets[ego.lane])
    lat = quintic.solve_coefficients(
        0.0, T_ret, np.array([fr.d, fr.d_dot, fr.d_ddot, d_lane, 0.0, 0.0]))

    tr = _time_grid(horizon, sample_dt_s)
    s, v, a = _idm_profile(scene, d_lane, tr, p)
    knots = np.vstack([tr, s, v, a])

    # Samples: d from the quintic (held after T_ret); s from the knots; jerk of s is 0.
    tc = np.minimum(tr, T_ret)
    d, dd, ddd, dddd = (x[0] for x in quintic.evaluate(lat, tc))
    after = tr > T_ret
    dd, ddd, dddd = (np.where(after, 0.0, x) for x in (dd, ddd, dddd))
    traj, _ = _profiles_to_trajectory(scene.time + tr, s, v, a, np.zeros_like(s),
                                      d, dd, ddd, dddd, path, params)
    return Plan(
        kind=PlanKind.FALLBACK if fallback else PlanKind.KEEP_LANE, target_lane=int(ego.lane),
        t0=float(scene.time), duration=T_ret, horizon=float(tr[-1]), reason=reason,
        optimiser=None,
        lat_coeffs=lat, lon_coeffs=None, lon_knots=knots, trajectory=traj, path=path,
    )
