"""The AFEP controller: the paper's planner driving the ego inside SUMO.

Every step, on the scene the observer built:

1. evaluate the fields U_a, U_b, U_c and the lane-change trigger (eq. 24);
2. in *keep-lane* mode: follow the lane centre, keeping side clearance to a neighbour over the
   line (after an emergency abort, back to it along the return quintic), and the leaders (IDM
   with a safe time gap), standing off a standing or crawling front vehicle (far enough back
   for a change within the steering limit to clear it), and
   when the trigger fires (or, behind such a vehicle, whenever the other lane is safe and
   attracts), plan the lane change with IPSO (eqs. 15-23); a plan that finds no
   candidate within the limits and safety gaps is a fallback: stay in the lane, retry later;
3. in *lane-change* mode: follow the plan; re-check it every ``replan_period_s`` against the
   new predictions (:func:`~afep_sumo.core.planner.plan_conflicts`: nothing is rebuilt while it
   holds) and replan when it no longer does, or at once when the situation changes (the target
   lane's leader or follower changes, or a leader brakes hard); a replan that fails aborts the
   change to the nearest lane centre, as a planned change within the limits when one exists,
   else as an emergency return (an ``emergency`` event); a change whose centre has not left its
   lane is taken back when that lane now offers clearly more speed than the target (its slow
   front vehicle moved into the target lane: a ``reconsider`` event);
4. inject the pose the plan gives for the *next* step with ``moveToXY`` and ``setSpeed``
   (SUMO applies remote poses after the other vehicles have moved in that step).

The ego's own kinematic state (s, d and their rates) is kept here, so plans start exactly
where the previous motion ended; the neighbours come from the scene.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from afep_sumo.control.controller import Controller, Mode
from afep_sumo.core.fields import lane_preference_key, lane_reference
from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.lanes import paper_lane
from afep_sumo.core.params import Kernel, LateralProfile, PlannerParams
from afep_sumo.core.planner import (
    LaneChangeSearch,
    Plan,
    idm_acceleration,
    keep_lane_plan,
    plan_conflicts,
    search_lane_change,
    shift_travel,
)
from afep_sumo.core.quintic import rest_to_rest_share_time
from afep_sumo.core.scene import Agent, FrenetState, Scene, VehicleState, fast_replace, nearest
from afep_sumo.core.trigger import TriggerDecision, evaluate_trigger
from afep_sumo.sim.adapter import Simulator


@dataclass
class EgoMotion:
    """The ego's road-frame state kept by the controller between steps."""

    s: float
    d: float
    v: float  # ground speed [m/s]
    a: float  # tangential acceleration [m/s^2]
    d_dot: float
    d_ddot: float
    s_dot: float | None = None  # exact road-frame rates while a plan is followed
    s_ddot: float | None = None


@dataclass(frozen=True)
class RunUp:
    """A lane change the ego wants but could not plan, behind a slower front vehicle."""

    target: int  # the lane it wants
    front: str  # the front vehicle that holds it back


@dataclass(frozen=True)
class Standoff:
    """A standing or crawling front vehicle the ego stands off (``standoff_below_mps``)."""

    lane: int  # the adjacent lane to pull out into (the lowest U_a)
    wanted: bool  # eq. 24's U_c and U_a conditions hold for it: a change into it is planned


#: The fraction of a lane change's travel after which the ego is clear of the vehicle it
#: leaves behind (a quintic reaches 70 % of a 3 m shift, the two half widths and the side
#: clearance, at 60 % of its duration).
RUN_UP_CLEAR_FRACTION = 0.6

#: Side clearance lane keeping keeps to a neighbour alongside [m].
LATERAL_CLEARANCE_M = 0.3
#: A neighbour this far (bumper to bumper) ahead or behind counts as alongside [m].
NUDGE_LOOKAHEAD_M = 5.0
#: Lane keeping's lateral law is in arc length; below this speed [m/s] it reads the slope of
#: the path from the lateral speed as if at this speed (a standing ego has no path to bend).
LANE_KEEP_V_MIN_MPS = 0.1
#: The standoff's gap beyond what a change needs to clear the front vehicle [m]: the plan's
#: gap buffer grows along the plan (``plan_gap_growth_mps``), and IDM only approaches its
#: gap.
STANDOFF_MARGIN_M = 1.0


class AfepController(Controller):
    """Drives the ego with the AFEP planner. See the module docstring for the loop."""

    name = "afep"
    drives_vehicle = True

    @classmethod
    def create(cls, params: PlannerParams, *, path: ReferencePath, rng: np.random.Generator,
               dt: float) -> AfepController:
        return cls(params, path=path, rng=rng, dt=dt)

    def __init__(self, params: PlannerParams, *, path: ReferencePath,
                 rng: np.random.Generator, dt: float) -> None:
        super().__init__(params)
        self.path = path
        self.rng = rng
        self.dt = dt
        self.mode: Mode = Mode.KEEP_LANE
        self.lane = 0
        self.plan: Plan | None = None
        #: Lateral profile of lane keeping: the quintic back to the lane centre of a
        #: keep-lane plan (after an abort, at the start), None once centred.
        self.lateral: Plan | None = None
        self._lat_clock = 0.0  # time along ``lateral`` [s], slowed at low speed
        self.motion: EgoMotion | None = None
        self.ego_id = ""
        self._next_replan = math.inf
        self._retry_after = -math.inf
        self._reconsider_after = -math.inf
        self._plan_context: tuple[Any, ...] = ()
        #: (s, path.frame_at(s)) of the last lane-keeping step's new s (its frame is the next
        #: step's at the ego's s when that step keeps the lane too)
        self._last_frame: tuple[float, tuple[float, float, float, float]] = (
            math.nan, (0.0, 0.0, 0.0, 0.0))
        #: vehicle id -> time [s] the courtesy to its signal began (see :meth:`_follow`),
        #: for the vehicles lane keeping yields to
        self._yielding: dict[str, float] = {}
        self._yielded_now: set[str] = set()
        #: The lane change the ego holds back for (see :meth:`_wanted_lane`), or None.
        self.run_up: RunUp | None = None
        #: The standing or crawling front vehicle stood off this step (:meth:`_standoff_for`).
        self.standoff: Standoff | None = None
        #: Called as ``on_plan(scene, target_lane, params, found)`` after every search
        #: (``found.plan`` None when it found no lane change); used to capture the
        #: optimiser's real problems (benchmarks/capture_problems.py).
        self.on_plan: Callable[[Scene, int, PlannerParams, LaneChangeSearch], None] | None = None

    # ------------------------------------------------------------------------------------
    def setup(self, sim: Simulator, scene: Scene) -> None:
        ego = scene.ego
        self.ego_id = ego.vid
        sim.take_control(ego.vid)
        self.lane = ego.lane
        self.motion = EgoMotion(s=ego.frenet.s, d=ego.frenet.d, v=ego.state.speed, a=0.0,
                                d_dot=0.0, d_ddot=0.0)
        # lane keeping brings the ego onto the lane centre (SUMO's insertion puts the body's
        # chord a few cm off it) with its bounded lateral motion
        self._lat_clock = 0.0
        self.lateral = None
        self._yielding.clear()

    def step(self, scene: Scene, sim: Simulator) -> None:
        started = time.perf_counter()
        plan_time = 0.0
        assert self.motion is not None
        scene = self._with_own_state(scene)
        t = scene.time
        decision = evaluate_trigger(scene, self.params)
        row = self.trigger_columns(decision)
        self.standoff = self._standoff_for(scene, decision)

        if self.mode is Mode.LANE_CHANGE and self.plan is not None:
            if t >= self.plan.t0 + self.plan.duration - 1e-9:
                self._event(t, "manoeuvre_end", target_lane=paper_lane(self.plan.target_lane))
                self.lane = self.plan.target_lane
                self.mode, self.plan = Mode.KEEP_LANE, None
            elif (why := self._reconsider_reason(scene)) is not None:
                plan_time += self._reconsider(scene, why)
            elif self._situation_changed(scene):
                plan_time += self._replan(scene, reoptimise=True)
            elif (t >= self._next_replan
                  and self.plan.t0 + self.plan.duration - t > self.params.lc_duration_min_s):
                # a periodic replan re-checks the plan against the current predictions and
                # optimises again only if it no longer holds; none in the last
                # lc_duration_min_s (a short T only sharpens the profile)
                plan_time += self._replan(scene, reoptimise=False)
        elif t >= self._retry_after and (wanted := self._wanted_lane(scene, decision)):
            target, why = wanted
            self._event(t, "trigger", target_lane=paper_lane(target),
                        reason=f"{why}u_b={decision.u_b:.3g} u_c={decision.u_c:.3g} "
                               f"u_a={decision.u_a_current:.3g}>{decision.u_a_adjacent:.3g}")
            plan_time += self._start_lane_change(scene, target)

        plan = self.plan
        if self.mode is Mode.LANE_CHANGE and plan is not None:
            x, y, heading, speed = self._follow_plan(t + self.dt)
            self._yielding.clear()  # courtesies are lane keeping's; a new lane, new ones
        else:
            x, y, heading, speed = self._keep_lane(scene)
        own = time.perf_counter() - started - plan_time
        sim.move(self.ego_id, x, y, heading, speed)
        log = self.log
        log.step_times_s.append(own)
        row["mode"] = self.mode
        row["target_lane"] = paper_lane(plan.target_lane) if plan is not None else ""
        row["planned_x_m"] = x
        row["planned_y_m"] = y
        row["planned_heading_rad"] = heading
        row["planned_speed_mps"] = speed
        log.steps.append(row)

    # ------------------------------------------------------------------------------------
    def _with_own_state(self, scene: Scene) -> Scene:
        """The scene with the ego's rates from the controller's own state (exact continuity)."""
        m = self.motion
        assert m is not None
        ego = scene.ego
        f = ego.frenet
        s_dot, s_ddot = m.s_dot, m.s_ddot
        if s_dot is None or s_ddot is None:  # lane keeping: from the speed and the offset
            scale = max(1.0 - scene.ref_curvature * m.d, 1e-9)
            if s_dot is None:
                s_dot = math.sqrt(max(m.v * m.v - m.d_dot * m.d_dot, 0.0)) / scale
            if s_ddot is None:
                s_ddot = m.a / scale
        frenet = FrenetState(f.s, f.d, s_dot, m.d_dot, s_ddot, m.d_ddot)
        e = ego.state
        state = VehicleState(e.x, e.y, e.heading, m.v, m.a, e.curvature, e.yaw_rate, e.length,
                             e.width)
        return fast_replace(scene, ego=fast_replace(ego, state=state, frenet=frenet))

    def _plan(self, scene: Scene, target: int, params: PlannerParams | None = None,
              warm_start: Plan | None = None,
              reoptimise: bool = True) -> tuple[LaneChangeSearch, float]:
        started = time.perf_counter()
        params = self._form_for(scene, params or self.params, warm_start)
        # no fallback plan: lane keeping is the controller's own, a failed search is only
        # reported
        found = search_lane_change(scene, target, self.path, params, self.rng,
                                   warm_start=warm_start, reoptimise=reoptimise)
        elapsed = time.perf_counter() - started
        self.log.plan_times_s.append(elapsed)
        if self.on_plan is not None:
            self.on_plan(scene, target, params, found)
        plan, opt = found.plan, found.optimiser
        self._event(scene.time, "plan" if plan is not None else "fallback",
                    target_lane=paper_lane(target), reason=found.reason,
                    cost=opt.cost, iterations=opt.iterations, evaluations=opt.evaluations,
                    status=opt.status,
                    duration_s=plan.duration if plan is not None else "",
                    shortest_duration_s=plan.shortest_duration if plan is not None else "",
                    end_speed_mps=plan.end_speed if plan is not None else "",
                    ramp_delay=float(opt.x[2]) if plan is not None and opt.x.size > 2 else "",
                    on_bound=" ".join(plan.on_bound) if plan is not None else "")
        if plan is None:
            self.log.n_fallbacks += 1
        return found, elapsed

    @staticmethod
    def _form_for(scene: Scene, params: PlannerParams, warm_start: Plan | None) -> PlannerParams:
        """The parameters of a plan: the arc form (on the numpy kernel) for a change planned
        from below ``arc_below_mps``, and for a re-plan of an arc plan (its continuation is
        the same curve); else ``params`` as they are."""
        if params.lateral_profile is LateralProfile.ARC or params.arc_below_mps <= 0.0:
            return params
        from_arc = warm_start is not None and warm_start.lat_span == warm_start.lat_span
        if from_arc or scene.ego.frenet.s_dot < params.arc_below_mps:
            return replace(params, lateral_profile=LateralProfile.ARC, kernel=Kernel.NUMPY)
        return params

    def _standoff_for(self, scene: Scene, decision: TriggerDecision) -> Standoff | None:
        """The standoff of this step: a front vehicle slower than ``standoff_below_mps`` with
        an adjacent lane to pull out into (the one with the lowest U_a), else None.

        Within the 2 deg steering limit every 3 m change takes 37 m of road
        (:func:`~afep_sumo.core.planner.shift_travel`), the first 60 % of it still behind a
        vehicle of the ego's width: an ego that stops close behind a standing vehicle can
        never pull out around it (``benchmarks/stress/stress_stopped.toml``: 0.3 % of runs
        did, stuck at 0.99 m/s). So lane keeping stands it off (:meth:`_standoff_gap`), and
        a change into the lane is planned whenever eq. 24's U_c and U_a conditions hold for
        it (its U_b condition is left out: a standing vehicle 40 m ahead barely repels, and
        by the time it does, the change no longer fits)."""
        p = self.params
        front = scene.front
        if (p.standoff_below_mps <= 0.0 or front is None or not front.vid
                or front.state.speed >= p.standoff_below_mps or not decision.per_lane
                or front.lane != self.lane):
            # (a front vehicle still in the other lane is one merging in: a courtesy's, see
            # :meth:`_follow`)
            return None
        lane = min(decision.per_lane, key=lambda a: lane_preference_key(a.lane, a.u_a))
        return Standoff(lane.lane, lane.cond_c and lane.cond_a)

    def _standoff_gap(self, scene: Scene) -> float:
        """The extra gap [m] lane keeping holds to a stood-off front vehicle (0 when none):
        the road a change within the steering limit travels before its lateral offset clears
        the vehicle's reach (the two half widths, the front's turned, and
        ``LATERAL_CLEARANCE_M``, as a share of the lane width along the rest-to-rest
        quintic), less what the vehicle itself moves on meanwhile (``1 - v_front / v_ref``,
        ``v_ref`` the pull-out lane's reference speed, as :meth:`_run_up_gap`), plus what a
        new plan's gap to it asks beyond IDM's standstill gap (its buffer and its time gap
        at ``v_ref``) and ``STANDOFF_MARGIN_M``: about 30 m bumper to bumper behind a
        standing car, the pull-out lane's reference at 8 m/s."""
        standoff = self.standoff
        front = scene.front
        if standoff is None or front is None:
            return 0.0
        p = self.params
        width = scene.road.lane_width
        share = (0.5 * scene.ego.state.width + front.lateral_reach()
                 + LATERAL_CLEARANCE_M) / width
        left, v_ref = self._gain_left(scene, front, standoff.lane)
        clear = rest_to_rest_share_time(share) * shift_travel(width, p)
        # what the plan's gap to it asks beyond IDM's standstill gap (= safety_gap_m): its
        # buffer, and its time gap at the speed the ego passes it (at most the lane's)
        need = p.plan_gap_buffer_m + p.safety_time_gap_s * v_ref
        return clear * left + need + STANDOFF_MARGIN_M

    def _wanted_lane(self, scene: Scene, decision: TriggerDecision) -> tuple[int, str] | None:
        """The lane to plan a change into now and why (a prefix of the trigger event's
        reason): the trigger's (eq. 24); behind a stood-off vehicle (:attr:`standoff`), its
        lane whenever it is safe and attractive; or, while the ego holds
        back for a change it could not plan (:attr:`run_up`), that lane as long as it is still
        safe and attractive (eq. 24's last two conditions; the first, U_b, falls as the ego
        drops back, which is the point) and the same front vehicle holds the ego back."""
        if decision.fire and decision.target_lane is not None:
            return decision.target_lane, ""
        if self.standoff is not None and self.standoff.wanted:
            return self.standoff.lane, "standoff, "
        run_up = self.run_up
        if run_up is None:
            return None
        if scene.front is None or scene.front.vid != run_up.front:
            self.run_up = None
            return None
        for lane in decision.per_lane:
            if lane.lane == run_up.target:
                if not lane.cond_a:
                    self.run_up = None  # the other lane no longer attracts
                    return None
                return (run_up.target, "run-up, ") if lane.cond_c else None
        return None

    def _run_up_gap(self, scene: Scene) -> float:
        """The extra gap [m] to hold to the front vehicle while :attr:`run_up` is set: what the
        ego gains on it before it is clear of it, when the change starts at the front vehicle's
        speed and ends at the target lane's reference speed (``RUN_UP_CLEAR_FRACTION`` of the
        travel the steering limit needs, :func:`~afep_sumo.core.planner.shift_travel`, times
        the relative speed), at most ``run_up_max_m``."""
        run_up = self.run_up
        front = scene.front
        p = self.params
        if run_up is None or front is None or p.run_up_max_m <= 0:
            return 0.0
        left, _ = self._gain_left(scene, front, run_up.target)
        travel = shift_travel(scene.road.lane_width, p)
        return min(RUN_UP_CLEAR_FRACTION * travel * left, p.run_up_max_m)

    def _gain_left(self, scene: Scene, front: Agent, lane: int) -> tuple[float, float]:
        """``(1 - v_front / v_ref, v_ref)``: the share of a change's road the ego gains on the
        slower ``front`` vehicle when it ends at ``lane``'s reference speed ``v_ref`` (at least
        the front vehicle's speed and 0.1 m/s); the run-up's and the standoff's gap."""
        v_front = max(float(front.state.speed), 0.0)
        v_ref = max(float(lane_reference(scene, lane, self.params)[1]), v_front, 0.1)
        return 1.0 - v_front / v_ref, v_ref

    def _start_lane_change(self, scene: Scene, target: int) -> float:
        found, elapsed = self._plan(scene, target)
        plan = found.plan
        if plan is None:
            self._retry_after = scene.time + self.params.retry_after_fallback_s
            front = scene.front
            if (self.run_up is None and front is not None and front.vid
                    and self.params.run_up_max_m > 0):
                self.run_up = RunUp(target, front.vid)
            return elapsed
        self.run_up = None
        if self.lateral is not None:  # a new change takes over from an emergency return
            self._event(scene.time, "emergency_end", target_lane=paper_lane(self.lane))
        self.mode, self.plan, self.lateral = Mode.LANE_CHANGE, plan, None
        form = ", arc form" if plan.lat_span == plan.lat_span else ""
        self._event(scene.time, "manoeuvre_start", target_lane=paper_lane(target),
                    reason=f"duration {plan.duration:.2f} s, end speed {plan.end_speed:.2f} m/s"
                           f"{form}")
        self._next_replan = scene.time + self.params.replan_period_s
        self._plan_context = self._context(scene, target)
        return elapsed

    def _replan(self, scene: Scene, reoptimise: bool) -> float:
        assert self.plan is not None
        target = self.plan.target_lane
        if not reoptimise:
            # a periodic re-check: the plan's own trajectory against the new predictions;
            # nothing is rebuilt while it holds
            started = time.perf_counter()
            conflicts = plan_conflicts(self.plan, scene, self.params)
            if not conflicts:
                elapsed = time.perf_counter() - started
                self.log.plan_times_s.append(elapsed)
                self._next_replan = scene.time + self.params.replan_period_s
                return elapsed
        # A replan may end the change later than planned (the ego may have had to slow down,
        # and a slower change needs longer for the same steering); the duration term of J
        # keeps it as short as the limits allow.
        remaining = max(self.plan.t0 + self.plan.duration - scene.time, self.dt)
        bounds = replace(self.params,
                         lc_duration_max_s=max(remaining, self.params.lc_duration_max_s),
                         lc_duration_min_s=min(self.params.lc_duration_min_s, remaining))
        found, elapsed = self._plan(scene, target, bounds,
                                    warm_start=self.plan,
                                    reoptimise=reoptimise)
        plan = found.plan
        if plan is None:
            if reoptimise and not plan_conflicts(self.plan, scene, self.params):
                # a new plan needs the planning buffer (plan_gap_buffer_m, _growth_mps); the
                # plan being followed only has to hold against the new predictions
                self._next_replan = scene.time + self.params.replan_period_s
                self._plan_context = self._context(scene, target)
                return elapsed
            return elapsed + self._abort(scene, found.reason)
        self.plan = plan
        self._next_replan = scene.time + self.params.replan_period_s
        self._plan_context = self._context(scene, target)
        return elapsed

    def _reconsider_reason(self, scene: Scene) -> str | None:
        """Why the active change has lost its point, or None: its centre is still in the lane
        it leaves (:attr:`lane`), and that lane now offers at least ``reconsider_gain_mps``
        more reference speed (:func:`~afep_sumo.core.fields.lane_reference`) than the target,
        a vehicle leaving it not counted: typically the slow front vehicle the change was to
        pass has moved into the target lane itself, ahead of the ego. Looked at no more often
        than every ``replan_period_s`` once a return was tried."""
        p = self.params
        plan = self.plan
        assert plan is not None
        origin, target = self.lane, plan.target_lane
        if (p.reconsider_gain_mps <= 0.0 or origin == target or scene.ego.lane != origin
                or scene.time < self._reconsider_after):
            return None
        v_target = lane_reference(scene, target, p)[1]
        if v_target + p.reconsider_gain_mps > p.desired_speed_mps:
            return None  # no lane's reference speed exceeds v_des: nothing to gain
        staying = [a for a in (scene.front, *scene.others) if a is not None
                   and not (a.lane == origin and a.merging_into not in (None, origin))]
        front = nearest(staying, origin, scene.ego, ahead=True)
        v_origin = lane_reference(replace(scene, front=front), origin, p)[1]
        if v_origin < v_target + p.reconsider_gain_mps:
            return None
        return (f"lane {paper_lane(origin)} now offers {v_origin:.2f} m/s, "
                f"lane {paper_lane(target)} {v_target:.2f} m/s")

    def _reconsider(self, scene: Scene, reason: str) -> float:
        """Take the active change back: a planned change into the lane it leaves, within the
        eq. 18 limits and the safety gaps (a ``reconsider`` event, then its ``plan``). When
        none exists the change goes on (it is still safe; this is not an abort)."""
        origin = self.lane
        self._reconsider_after = scene.time + self.params.replan_period_s
        self._event(scene.time, "reconsider", target_lane=paper_lane(origin), reason=reason)
        found, elapsed = self._plan(scene, origin)
        back = found.plan
        if back is None:
            return elapsed
        self.plan = back
        self._next_replan = scene.time + self.params.replan_period_s
        self._plan_context = self._context(scene, origin)
        return elapsed

    def _abort(self, scene: Scene, reason: str) -> float:
        """Abandon the lane change: back to the centre of the lane the ego is nearest to (back,
        or on into the target lane once past the line: the way out of the other lane is the
        shorter one).

        First as a planned change into that lane (IPSO within the eq. 18 limits and the safety
        gaps); only when none exists, an *emergency* return: a lateral quintic continuous in
        d, d_dot, d_ddot within ``abort_duration_s`` (or as long as the body's turn against the
        lane allows), which may exceed the comfort limits; speed by IDM. The emergency is an
        event of its own (``emergency``, with its duration), so the report can tell its limit
        excursions from the comfort violations. ``scene`` carries the ego's own state."""
        origin = scene.ego.lane
        self._event(scene.time, "abort", target_lane=paper_lane(origin), reason=reason)
        found, elapsed = self._plan(scene, origin)
        back = found.plan
        self._retry_after = scene.time + self.params.retry_after_fallback_s
        if back is not None:
            self.plan = back
            self._next_replan = scene.time + self.params.replan_period_s
            self._plan_context = self._context(scene, origin)
            return elapsed
        self.lane = origin
        home = replace(scene, ego=replace(scene.ego, lane=origin))
        self._lat_clock = 0.0
        duration = self._abort_duration(scene, origin)
        self.lateral = keep_lane_plan(home, self.path, self.params, reason=reason,
                                      return_s=duration)
        self._event(scene.time, "emergency", target_lane=paper_lane(origin), duration_s=duration,
                    reason=f"no return within the limits: {found.reason}")
        self.mode, self.plan = Mode.KEEP_LANE, None
        return elapsed

    def _abort_duration(self, scene: Scene, origin: int) -> float:
        """Time to get back to the origin lane: ``abort_duration_s``, or longer where the body
        would turn more than ``abort_heading_max_deg`` against the lane (a quintic's peak
        lateral speed is 1.875 |Delta d| / T)."""
        p = self.params
        offset = abs(scene.road.lane_offsets[origin] - scene.ego.frenet.d)
        along = max(scene.ego.state.speed, 0.5) * math.tan(math.radians(p.abort_heading_max_deg))
        return min(max(p.abort_duration_s, 1.875 * offset / along), p.lc_duration_max_s)

    @staticmethod
    def _context(scene: Scene, target: int) -> tuple[Any, ...]:
        lead = scene.adjacent_leaders.get(target) if target != scene.ego.lane else scene.front
        fol = scene.adjacent_followers.get(target) if target != scene.ego.lane else scene.rear
        return (lead.vid if lead else None, fol.vid if fol else None,
                scene.front.vid if scene.front else None)

    def _situation_changed(self, scene: Scene) -> bool:
        assert self.plan is not None
        if self._context(scene, self.plan.target_lane) != self._plan_context:
            return True
        m = self.motion
        assert m is not None
        for leader in (scene.front, scene.adjacent_leaders.get(self.plan.target_lane)):
            if leader is not None and self._idm(m, leader, scene) < -self.params.idm_decel_mps2:
                return True
        return False

    # ------------------------------------------------------------------------------------
    def _idm(self, m: EgoMotion, leader: Agent | None, scene: Scene,
             extra_gap: float = 0.0) -> float:
        if leader is None:
            return idm_acceleration(m.v, self.params.desired_speed_mps, math.inf, 0.0,
                                    self.params)
        scale = 1.0 - scene.ref_curvature * 0.5 * (m.d + leader.frenet.d)
        gap = ((leader.frenet.s - scene.ego.frenet.s) * scale
               - 0.5 * (leader.state.length + scene.ego.state.length)) - extra_gap
        return idm_acceleration(m.v, self.params.desired_speed_mps, gap,
                                m.v - leader.state.speed, self.params, leader.state.accel)

    def _follow(self, m: EgoMotion, leader: Agent | None, scene: Scene) -> float:
        """Lane keeping's acceleration for one leader: IDM; for a vehicle that only signals
        into the ego's lane, a courtesy instead: none while it is alongside (it changes behind
        or in front once there is room), else IDM braking no harder than
        ``merge_yield_decel_mps2`` and none once the ego is down to its speed (the gap then
        opens by itself)."""
        yield_decel = self.params.merge_yield_decel_mps2
        if leader is None or yield_decel <= 0.0 or not self._only_signals(scene, leader):
            return self._idm(m, leader, scene)
        if leader.frenet.s - scene.ego.frenet.s <= 0.5 * (leader.state.length
                                                          + scene.ego.state.length):
            return self._idm(m, None, scene)
        since = self._yielding.setdefault(leader.vid, scene.time)
        self._yielded_now.add(leader.vid)
        if scene.time - since >= self.params.merge_yield_max_s:
            return self._idm(m, None, scene)  # it waits for another gap: passed
        a = max(self._idm(m, leader, scene), -yield_decel)
        return max(a, 0.0) if m.v <= leader.state.speed else a

    def _only_signals(self, scene: Scene, a: Agent) -> bool:
        """Whether ``a`` is in another lane and merging into the ego's, its body not yet over
        the line (SUMO's drivers signal first and change when the gap is safe)."""
        if a.merging_into != self.lane or a.lane == self.lane:
            return False
        edge = abs(float(a.frenet.d) - float(scene.road.lane_offsets[self.lane]))
        return edge - a.lateral_reach() >= 0.5 * scene.road.lane_width

    def _leaders_ahead(self, scene: Scene) -> list[Agent | None]:
        """The leader of every lane the ego's body overlaps (two while it straddles a line),
        and every vehicle ahead whose body overlaps the ego's laterally (a neighbour that
        drifts over the line further than lane keeping can make room for is followed)."""
        m = self.motion
        assert m is not None
        reach = 0.5 * (scene.road.lane_width + scene.ego.state.width)
        leaders: list[Agent | None] = [scene.front]
        for k, leader in scene.adjacent_leaders.items():
            if leader is not None and abs(m.d - scene.road.lane_offsets[k]) < reach:
                leaders.append(leader)
        half_w = 0.5 * scene.ego.state.width
        for a in scene.others:
            # its body's reach across the road, turned with it: a slow vehicle that leaves
            # the ego's lane keeps its rear corner in it after its centre has left
            if (a.frenet.s > scene.ego.frenet.s
                    and abs(a.frenet.d - m.d) < half_w + a.lateral_reach()):
                leaders.append(a)
        return leaders

    def _nudge(self, scene: Scene) -> float:
        """Offset from the lane centre [m] that keeps ``LATERAL_CLEARANCE_M`` to a neighbour
        whose body reaches towards the ego's lane alongside it (SUMO's sublane model lets vans
        drift up to about 0.55 m over the line), within the ego's own lane."""
        ego = scene.ego
        d_lane = scene.road.lane_offsets[self.lane]
        half_e = 0.5 * ego.state.width
        room = max(0.5 * scene.road.lane_width - half_e - 0.1, 0.0)
        left = right = 0.0
        for a in scene.others:
            ds = a.frenet.s - ego.frenet.s
            if abs(ds) > 0.5 * (a.state.length + ego.state.length) + NUDGE_LOOKAHEAD_M:
                continue
            edge = a.frenet.d - d_lane
            if abs(edge) < 0.5 * scene.road.lane_width:
                continue  # in the ego's lane: followed, not passed
            reach = a.lateral_reach()
            if edge > 0:  # on the left: its right edge against the ego's left edge
                short = LATERAL_CLEARANCE_M - (edge - reach - half_e)
                right = max(right, short)
            else:
                short = LATERAL_CLEARANCE_M - (-edge - reach - half_e)
                left = max(left, short)
        if right > 0 and left > 0:
            return 0.0  # squeezed from both sides: the centre (and the speed) it is
        return min(max(left - right, -room), room)  # np.clip's result, without numpy

    def _keep_lane(self, scene: Scene) -> tuple[float, float, float, float]:
        """One step of lane keeping: IDM behind the leaders; laterally on the lane centre, or
        along the return quintic on a clock slowed where the ego is slow (so the body never
        turns more than ``abort_heading_max_deg`` against the lane: a time-based quintic would
        keep its lateral speed while the ego brakes and swing it across)."""
        m = self.motion
        assert m is not None
        p = self.params
        dt = self.dt
        yielded = self._yielded_now
        yielded.clear()
        a = min([self._follow(m, leader, scene) for leader in self._leaders_ahead(scene)])
        if self._yielding:
            # a courtesy ends with the signal (or the vehicle falling out of the leaders): the
            # next signal gets a courtesy of its own
            for vid in [v for v in self._yielding if v not in yielded]:
                del self._yielding[vid]
        # not during an emergency return: braking there slows the way back (the body's turn
        # is capped by the speed) while the ego still reaches into the other lane
        extra = self._run_up_gap(scene) if self.lateral is None else 0.0
        if extra > 0.0 and scene.front is not None:  # a run-up gap needs a front vehicle
            # the run-up: IDM behind the front vehicle as if it were ``extra`` closer, braking
            # gently for it (the plain IDM above still brakes as hard as safety needs)
            a_run = max(self._idm(m, scene.front, scene, extra), -p.run_up_decel_mps2)
            if m.v <= 0.5 * scene.front.state.speed:
                a_run = max(a_run, 0.0)  # not below half its speed: the change needs speed
            a = min(a, a_run)
        standoff = self._standoff_gap(scene) if self.lateral is None else 0.0
        if standoff > 0.0 and scene.front is not None and self.standoff is not None:
            # the standoff: IDM as if the front vehicle were ``standoff`` closer, braking no
            # harder than IDM's comfortable deceleration and never below the vehicle's speed
            # (the gap comes from the approach; it is not opened by crawling: dense traffic
            # cuts into it, and a long vehicle pulling out from behind sweeps its rear corner
            # over an ego that crawls where it pulls out); an ego already slower holds its
            # speed until the gap has opened
            floor = scene.front.state.speed
            a_off = max(self._idm(m, scene.front, scene, standoff), -p.idm_decel_mps2,
                        min((floor - m.v) / dt, 0.0))
            a = min(a, a_off)
        # comfort: a positive acceleration builds up with bounded jerk; braking (and the end
        # of braking) is never delayed
        a = min(a, max(m.a, 0.0) + p.jerk_max_mps3 * dt)
        a = min(max(a, -p.emergency_decel_mps2), p.accel_max_mps2)
        v_new = max(m.v + a * dt, 0.0)
        a = (v_new - m.v) / dt
        dist = 0.5 * (m.v + v_new) * dt
        lat = self.lateral
        if lat is not None and self._lat_clock < lat.duration:
            tan_max = math.tan(math.radians(p.abort_heading_max_deg))
            _, rate_q, _ = lat.lateral_at(lat.t0 + self._lat_clock)
            rate = min(1.0, v_new * tan_max / abs(rate_q)) if rate_q else 1.0
            self._lat_clock = min(self._lat_clock + rate * dt, lat.duration)
            d_new, d_dot, d_ddot = lat.lateral_at(lat.t0 + self._lat_clock)
            d_dot, d_ddot = rate * d_dot, rate * rate * d_ddot
        else:
            if lat is not None:  # the emergency return has reached the lane centre
                self._event(scene.time, "emergency_end", target_lane=paper_lane(self.lane))
            self.lateral = None
            d_new, d_dot, d_ddot = self._lateral_keep(scene, m, v_new, dist)
        d_step = d_new - m.d
        along = math.sqrt(max(dist * dist - d_step * d_step, 0.0))
        # the road's frame at m.s: the previous step's at its s_new when it kept the lane too
        last_s, frame = self._last_frame
        kappa = (frame if last_s == m.s else self.path.frame_at(m.s))[3]
        s_new = m.s + along / max(1.0 - kappa * 0.5 * (m.d + d_new), 1e-9)
        self.motion = EgoMotion(s_new, d_new, v_new, a, d_dot, d_ddot)
        along_rate = math.sqrt(max(v_new * v_new - d_dot * d_dot, 0.0))
        frame = self.path.frame_at(s_new)
        self._last_frame = (s_new, frame)
        x, y, heading = self.path.pose_in_frame(frame, d_new, along_rate, d_dot)
        return x, y, heading, v_new

    def _lateral_keep(self, scene: Scene, m: EgoMotion, v: float,
                      dist: float) -> tuple[float, float, float]:
        """One step of the lateral offset in lane keeping: towards the lane centre plus the
        :meth:`_nudge`, critically damped along the road, so that the path has one shape
        whatever the speed along it. The law is in arc length: the slope ``d' = d_dot / v``
        and ``d'' = w^2 (target - d) - 2 w d'`` with ``w = 1 / v`` (1 rad/s in time at a
        steady speed), ``|d''| <= 0.5 tan(delta_max) / wheelbase`` (the path's added curvature
        well inside the steering limit) and ``|d'| <= tan 2 deg``, over the step's travel
        ``dist``. A law in time kept the lateral speed while the ego braked and bent the path
        (``d'' = (d_ddot - d' a) / v^2``: 3.6 deg of manoeuvre steering in a stress run braking
        from 4.75 m/s 4.6 cm off the lane centre, 6.7 deg in the case of
        ``tests/test_controller_interaction.py``, braking from 4.7 m/s with 2 cm/s of
        lateral speed)."""
        p = self.params
        dt = self.dt
        target = scene.road.lane_offsets[self.lane] + self._nudge(scene)
        if abs(target - m.d) < 1e-4 and abs(m.d_dot) < 1e-4:
            return target, 0.0, 0.0
        slope_max = math.tan(math.radians(2.0))
        bend_max = 0.5 * math.tan(math.radians(p.delta_max_deg)) / p.wheelbase_m
        v_ref = max(m.v, LANE_KEEP_V_MIN_MPS)
        slope = min(max(m.d_dot / v_ref, -slope_max), slope_max)
        w = 1.0 / v_ref
        bend = w * w * (target - m.d) - 2.0 * w * slope
        bend = min(max(bend, -bend_max), bend_max)
        slope_new = min(max(slope + bend * dist, -slope_max), slope_max)
        d_dot = slope_new * v
        return m.d + 0.5 * (slope + slope_new) * dist, d_dot, (d_dot - m.d_dot) / dt

    def _follow_plan(self, t: float) -> tuple[float, float, float, float]:
        plan = self.plan
        assert plan is not None
        (x, y, heading, speed, accel), (s, s_dot, s_ddot, d, d_dot, d_ddot) = plan.state_at(t)
        self.motion = EgoMotion(s=s, d=d, v=speed, a=accel, d_dot=d_dot, d_ddot=d_ddot,
                                s_dot=s_dot, s_ddot=s_ddot)
        return x, y, heading, speed

    def _event(self, t: float, event: str, **fields: Any) -> None:
        self.log.events.append({"time_s": t, "vehicle": self.ego_id, "event": event, **fields})
