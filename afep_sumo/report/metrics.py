"""Everything the reports say about a run, computed once after the loop, vectorised.

Input: the per-step snapshot of every vehicle (:class:`RunRecord`). Output: the trace (one row
per vehicle per step, in the road frame too), the events and the one-row summary whose columns
are :data:`afep_sumo.report.files.SUMMARY_COLUMNS`.

Definitions (also in ``docs/metrics.md``):
- ``collisions``: contact events of the ego found by the product's own check (oriented
  rectangles of the ego against every other vehicle, every step; a contact lasting several steps
  counts once); ``collisions_sumo``: collision events involving the ego that SUMO reported.
- ``min_gap_m``: smallest bumper-to-bumper gap along the lane between the ego and any vehicle that
  shares its lateral space; ``min_ttc_s``: smallest gap / closing speed over such pairs.
- ego dynamics (lateral acceleration and jerk, yaw rate, side slip, steering) from the executed
  trajectory (finite differences of the positions SUMO reports), by the kinematic bicycle model
  of :mod:`afep_sumo.core.dynamics`; ``limit_violations``: steps at which at least one of the
  paper's four limits (eq. 18) is exceeded.
- lane changes: switches of the lane whose centre is nearest to the ego; a change starts at
  the last step the ego was within ``LANE_TOLERANCE_M`` of its old lane centre, and ends at the
  first step it is within that of the new one.
"""

from __future__ import annotations

import contextlib
import gzip
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from afep_sumo.control.controller import EGO_COLUMNS, ControllerLog
from afep_sumo.core.dynamics import global_trajectory_dynamics, limits
from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.lanes import paper_lane
from afep_sumo.core.safety import (
    bumper_gap_and_ttc,
    contact_onsets,
    lateral_half_extent,
    rectangles_overlap,
)
from afep_sumo.core.scene import RoadInfo
from afep_sumo.report.files import EVENT_COLUMNS, SCHEMA_VERSION, SUMMARY_COLUMNS, rows_frame
from afep_sumo.scenario.model import Scenario
from afep_sumo.sim.adapter import Collision

LANE_TOLERANCE_M = 0.1
#: Event names of events.csv for a controller's lane-change manoeuvre (its plan started and
#: finished executing); ``lane_change_start`` / ``lane_change_end`` are the observed switch of
#: lanes (from the trace). Older controller names are written under the new ones.
MANOEUVRE_START, MANOEUVRE_END = "manoeuvre_start", "manoeuvre_end"

TRACE_COLUMNS: tuple[str, ...] = (
    "time_s", "vehicle", "role", "x_m", "y_m", "heading_rad", "speed_mps", "accel_mps2",
    "curvature_1pm", "yaw_rate_radps", "s_m", "d_m", "angle_deg", "lane", "sumo_lane_index",
    *EGO_COLUMNS,
    "lat_accel_mps2", "lat_jerk_mps3", "slip_deg", "steer_deg", "steer_manoeuvre_deg",
)


@dataclass(frozen=True)
class RunRecord:
    scenario: Scenario
    controller: str
    road: RoadInfo
    path: ReferencePath
    centreline_offset: float
    ids: tuple[str, ...]
    roles: tuple[str, ...]
    times: np.ndarray  # (T,)
    snapshots: np.ndarray  # (T, N, 6)
    sumo_collisions: list[Collision]
    log: ControllerLog
    wall_time_s: float
    sumo_dir: Path
    sumo_command: list[str]
    ego_controlled: bool
    replay_command: list[str] = field(default_factory=list)


@dataclass
class Reports:
    trace: pd.DataFrame
    events: pd.DataFrame
    summary: dict[str, Any] = field(default_factory=dict)

    def summary_frame(self) -> pd.DataFrame:
        return rows_frame([self.summary], SUMMARY_COLUMNS)


@dataclass(frozen=True)
class Kinematics:
    """Every vehicle over the run, arrays of shape (T, N)."""

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    s: np.ndarray  # unwrapped over time
    d: np.ndarray
    kappa_r: np.ndarray
    psi_r: np.ndarray
    yaw_rate: np.ndarray
    curvature: np.ndarray
    angle_deg: np.ndarray
    lane: np.ndarray
    sumo_lane: np.ndarray


#: A SUMO-driven vehicle's position that lies this far [m] from where its last step's motion
#: carried it on, while the next step is back on that course (within half as far), is one of
#: SUMO's one-step jumps (up to about a lane width sideways at its sublane lane-index switch)
#: and is reported at the midpoint of the steps around it. Off the course by 0.5 m in a 0.1 s
#: step is 50 m/s² of acceleration; SUMO's vehicles brake at 9 m/s² at most (0.09 m).
POSITION_SPIKE_M = 0.5


def drop_position_spikes(x: np.ndarray, y: np.ndarray,
                         sumo_driven: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` of shape (T, N) with the one-step position jumps of SUMO-driven vehicles
    replaced by the midpoint of the steps around them (:data:`POSITION_SPIKE_M`).

    SUMO can report a vehicle that changes lanes in its sublane model about a lane width
    sideways for the one step at which its lane index switches (`random_traffic` seed 640,
    SUMO's own ego: d 2.05 -> 4.86 -> 1.87 m, 2.8 m inside the road's inner edge for 0.1 s).
    A real vehicle cannot leave its course by a metre in 0.1 s and be back on it the next.
    Step t is such a jump when it lies more than the threshold from ``p[t-1] + (p[t-1] -
    p[t-2])`` and step t + 1 lies within half that distance of ``p[t-1] + 2 (p[t-1] -
    p[t-2])``. A jump that persists (a teleport) is kept: the step after it is off the old
    course as far.
    """
    if x.shape[0] < 4:
        return x, y
    vx, vy = x[1:-2] - x[:-3], y[1:-2] - y[:-3]  # the motion of step t - 1, t = 2 .. T - 2
    off_t = np.hypot(x[2:-1] - (x[1:-2] + vx), y[2:-1] - (y[1:-2] + vy))
    off_n = np.hypot(x[3:] - (x[1:-2] + 2.0 * vx), y[3:] - (y[1:-2] + 2.0 * vy))
    spike = (off_t > POSITION_SPIKE_M) & (off_n < 0.5 * off_t) & sumo_driven[2:-1]
    if not spike.any():
        return x, y
    x, y = x.copy(), y.copy()
    x[2:-1] = np.where(spike, 0.5 * (x[1:-2] + x[3:]), x[2:-1])
    y[2:-1] = np.where(spike, 0.5 * (y[1:-2] + y[3:]), y[2:-1])
    return x, y


def kinematics(rec: RunRecord) -> Kinematics:
    snap = rec.snapshots
    T, N = snap.shape[:2]
    sumo_driven = np.ones((T, N), dtype=bool)
    if rec.ego_controlled:  # from the first move on; the inserted state is SUMO's
        sumo_driven[1:, rec.roles.index("ego")] = False
    x, y = drop_position_spikes(snap[..., 0], snap[..., 1], sumo_driven)
    heading = snap[..., 2]
    s_flat, d_flat = rec.path.to_frenet(np.stack([x.ravel(), y.ravel()], axis=1))
    length = rec.path.length
    s_wrapped = s_flat.reshape(T, N)
    d = d_flat.reshape(T, N)
    s = np.unwrap(s_wrapped * (2.0 * math.pi / length), axis=0) * (length / (2.0 * math.pi))
    # one lap per vehicle, continuous: at t = 0 every s lies in [-L/2, L/2) (a vehicle just
    # behind the start of the reference has a small negative s, not one close to L)
    s = s - length * np.floor((s[:1] + 0.5 * length) / length)
    kappa_r = rec.path.curvature(s_wrapped.ravel()).reshape(T, N)
    psi_r = rec.path.heading(s_wrapped.ravel()).reshape(T, N)
    ratio = (1.0 - kappa_r * d) / (1.0 - kappa_r * rec.centreline_offset)
    speed = np.where(sumo_driven, snap[..., 3] * ratio, snap[..., 3])
    accel = np.where(sumo_driven, snap[..., 4] * ratio, snap[..., 4])
    heading_u = np.unwrap(heading, axis=0)
    yaw_rate = np.gradient(heading_u, rec.times, axis=0)  # T >= 3 (see build_reports)
    lane_curv = kappa_r / np.maximum(1.0 - kappa_r * d, 1e-9)
    with np.errstate(divide="ignore", invalid="ignore"):
        curvature = np.where(speed > 0.1, yaw_rate / speed, lane_curv)
    angle = np.degrees(np.unwrap(np.arctan2(y, x), axis=0))
    offsets = np.asarray(rec.road.lane_offsets)
    lane = np.argmin(np.abs(d[..., None] - offsets), axis=-1)
    return Kinematics(x=x, y=y, heading=heading, speed=speed, accel=accel, s=s, d=d,
                      kappa_r=kappa_r, psi_r=psi_r, yaw_rate=yaw_rate, curvature=curvature,
                      angle_deg=angle, lane=lane, sumo_lane=snap[..., 5].astype(int))


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles [rad] into (-pi, pi] (NaN stays NaN)."""
    out = np.mod(a + math.pi, 2.0 * math.pi) - math.pi
    return np.where(out == -math.pi, math.pi, out)


def lane_changes(times: np.ndarray, lane: np.ndarray, d: np.ndarray,
                 offsets: np.ndarray) -> list[tuple[float, float, int, int]]:
    """(start, end, from lane, to lane) of each switch of the nearest lane (see module doc)."""
    out = []
    switches = np.flatnonzero(lane[1:] != lane[:-1]) + 1
    for k in switches:
        a, b = int(lane[k - 1]), int(lane[k])
        i = k - 1
        while i > 0 and abs(d[i] - offsets[a]) > LANE_TOLERANCE_M:
            i -= 1
        j = k
        while j < len(d) - 1 and abs(d[j] - offsets[b]) > LANE_TOLERANCE_M:
            j += 1
        out.append((float(times[i]), float(times[j]), a, b))
    return out


def ssm_min_ttc(sumo_dir: Path) -> float:
    """Smallest TTC in SUMO's SSM output, ssm.xml or ssm.xml.gz (inf when none or no file)."""
    path = Path(sumo_dir) / "ssm.xml"
    best = math.inf
    if not path.exists():
        path = path.with_name("ssm.xml.gz")
        if not path.exists():
            return best
    try:
        with (gzip.open(path, "rb") if path.suffix == ".gz" else open(path, "rb")) as fh:
            for _, elem in ET.iterparse(fh):
                if elem.tag == "minTTC":
                    with contextlib.suppress(ValueError):
                        best = min(best, float(elem.get("value", "NA")))
                elif elem.tag == "conflict":
                    elem.clear()
    except (ET.ParseError, OSError, EOFError):
        return best
    return best


def _finite(value: float) -> float | str:
    return float(value) if np.isfinite(value) else ""


#: Below this speed [m/s] a vehicle's steering is not computed from its path (see below):
#: the curvature of finite-differenced positions grows as 1 / v^3 with their rounding noise.
STEER_MIN_SPEED_MPS = 1.0
#: An emergency's window in the limit count reaches this many steps beyond its ends: the
#: executed curvature comes from central differences of the positions.
EMERGENCY_MARGIN_STEPS = 2


def _first_lane_change_plan(events: list[dict[str, Any]]) -> tuple[float, float] | None:
    """(duration, shortest duration) [s] of the plan that began the first lane change."""
    last_plan = None
    for ev in events:
        if ev["event"] == "plan" and ev.get("duration_s", "") != "":
            last_plan = ev
        elif ev["event"] == MANOEUVRE_START and last_plan is not None:
            return float(last_plan["duration_s"]), float(last_plan["shortest_duration_s"])
    return None


@dataclass(frozen=True)
class _Ego:
    """The ego's column and the footprints of every vehicle [m], shape (N,)."""

    index: int
    others: list[int]
    lengths: np.ndarray
    widths: np.ndarray


@dataclass(frozen=True)
class _Gaps:
    contacts: int  # contact onsets by the own check
    min_gap_m: float
    min_ttc_s: float


@dataclass(frozen=True)
class _EgoDynamics:
    """The ego's executed dynamics (eq. 18), arrays of shape (T,); ``violated`` marks the steps
    over at least one limit."""

    lat_accel: np.ndarray
    lat_jerk: np.ndarray
    yaw_rate: np.ndarray
    slip: np.ndarray
    steer_abs: np.ndarray
    steer_manoeuvre: np.ndarray
    violated: np.ndarray


def build_reports(rec: RunRecord) -> Reports:
    """The trace, events and summary of a run of at least 3 samples (2 steps: the
    configuration's minimum; the ego's dynamics are central differences). The module
    docstring has the definitions."""
    kin = kinematics(rec)
    ego = _ego(rec)
    events: list[dict[str, Any]] = list(rec.log.events)
    gaps = _contacts_and_gaps(rec, kin, ego, events)
    n_sumo = _sumo_collisions(rec, ego, events)
    dyn = _ego_dynamics(rec, kin, ego)
    changes = _lane_change_events(rec, kin, ego, events)
    summary = _summary(rec, kin, ego, gaps, n_sumo, dyn, changes)
    trace = _trace(rec, kin, ego, dyn)
    events.sort(key=lambda ev: ev["time_s"])
    return Reports(trace=trace, events=rows_frame(events, EVENT_COLUMNS), summary=summary)


def _ego(rec: RunRecord) -> _Ego:
    scenario = rec.scenario
    e = rec.roles.index("ego")
    specs = {v.id: v for v in scenario.vehicles}
    return _Ego(index=e, others=[i for i in range(len(rec.ids)) if i != e],
                lengths=np.array([scenario.vtype_of(specs[i]).length_m for i in rec.ids]),
                widths=np.array([scenario.vtype_of(specs[i]).width_m for i in rec.ids]))


def _contacts_and_gaps(rec: RunRecord, kin: Kinematics, ego: _Ego,
                       events: list[dict[str, Any]]) -> _Gaps:
    """The own contact check (events ``collision_own`` appended) and the bumper gaps and TTC
    to every other vehicle sharing the ego's lateral space."""
    if not ego.others:
        return _Gaps(0, math.inf, math.inf)
    e, o = ego.index, np.array(ego.others)
    lengths, widths = ego.lengths, ego.widths
    ego_xy = np.stack([kin.x[:, e], kin.y[:, e]], axis=-1)[:, None, :]
    oth_xy = np.stack([kin.x[:, o], kin.y[:, o]], axis=-1)
    overlap = rectangles_overlap(ego_xy, kin.heading[:, e:e + 1], lengths[e], widths[e],
                                 oth_xy, kin.heading[:, o], lengths[o], widths[o])
    n_contacts = contact_onsets(overlap)
    before = np.vstack([np.zeros((1, len(o)), dtype=bool), overlap[:-1]])
    for k, j in zip(*np.nonzero(overlap & ~before), strict=True):
        events.append({"time_s": float(rec.times[k]), "vehicle": rec.ids[e],
                       "event": "collision_own", "other": rec.ids[o[j]]})
    length = rec.path.length
    ds = (kin.s[:, o] - kin.s[:, e:e + 1] + 0.5 * length) % length - 0.5 * length
    d_mid = 0.5 * (kin.d[:, o] + kin.d[:, e:e + 1])
    ds = ds * (1.0 - kin.kappa_r[:, e:e + 1] * d_mid)
    dd = kin.d[:, o] - kin.d[:, e:e + 1]
    v_along = kin.speed * np.cos(kin.heading - kin.psi_r)
    closing = np.where(ds > 0.0, v_along[:, e:e + 1] - v_along[:, o],
                       v_along[:, o] - v_along[:, e:e + 1])
    gap, ttc = bumper_gap_and_ttc(ds, dd, closing, lengths[e], widths[e], lengths[o],
                                  widths[o])
    return _Gaps(n_contacts, float(np.min(gap)) if gap.size else math.inf,
                 float(np.min(ttc)) if ttc.size else math.inf)


def _sumo_collisions(rec: RunRecord, ego: _Ego, events: list[dict[str, Any]]) -> int:
    """SUMO's collisions involving the ego, one per contact (events ``collision_sumo``)."""
    ego_id = rec.ids[ego.index]
    dt = rec.scenario.simulation.step_length_s
    last_seen: dict[tuple[str, str], float] = {}
    n_sumo = 0
    for c in rec.sumo_collisions:
        if ego_id not in (c.collider, c.victim):
            continue
        pair = (c.collider, c.victim)
        if pair not in last_seen or c.time - last_seen[pair] > 1.5 * dt:
            n_sumo += 1
            events.append({"time_s": c.time, "vehicle": ego_id, "event": "collision_sumo",
                           "other": c.victim if c.collider == ego_id else c.collider,
                           "reason": c.kind})
        last_seen[pair] = c.time
    return n_sumo


def _ego_dynamics(rec: RunRecord, kin: Kinematics, ego: _Ego) -> _EgoDynamics:
    """The ego's executed dynamics by the bicycle model and the steps over a limit."""
    e = ego.index
    params = rec.scenario.planner
    kappa_lane = kin.kappa_r[:, e] / np.maximum(1.0 - kin.kappa_r[:, e] * kin.d[:, e], 1e-9)
    dyn = global_trajectory_dynamics(rec.times, kin.x[:, e], kin.y[:, e], params,
                                     kappa_road=kappa_lane).dynamics
    lim = limits(params)
    # A vehicle (nearly) standing still has no defined path curvature: its steering is taken
    # as road following there (the manoeuvre part 0), never a 92 deg artefact of dividing a
    # heading wobble by a speed near 0.
    moving = np.abs(dyn.speed) >= STEER_MIN_SPEED_MPS
    steer_manoeuvre = np.where(moving, dyn.steer_manoeuvre, 0.0)
    steer_abs = np.where(moving, dyn.steer_abs, np.arctan(params.wheelbase_m * kappa_lane))
    steer_limited = steer_manoeuvre if lim.steer_road else steer_abs
    slip = np.where(moving, dyn.slip, 0.0)  # nor a side slip
    v_x = np.maximum(np.abs(dyn.speed), 0.1)
    violated = (
        (np.abs(dyn.lat_accel) > lim.lat_accel * (1 + 1e-9))
        | (np.abs(dyn.yaw_rate) * v_x > lim.yaw_accel * (1 + 1e-9))
        | (np.abs(slip) > lim.slip * (1 + 1e-9))
        | (np.abs(steer_limited) > lim.steer * (1 + 1e-9))
    )
    return _EgoDynamics(lat_accel=dyn.lat_accel, lat_jerk=dyn.lat_jerk, yaw_rate=dyn.yaw_rate,
                        slip=slip, steer_abs=steer_abs, steer_manoeuvre=steer_manoeuvre,
                        violated=violated)


def _lane_change_events(rec: RunRecord, kin: Kinematics, ego: _Ego,
                        events: list[dict[str, Any]]) -> list[tuple[float, float, int, int]]:
    """The ego's lane changes (start, end, from, to lane index); events
    ``lane_change_start`` / ``lane_change_end`` appended."""
    e, ego_id = ego.index, rec.ids[ego.index]
    offsets = np.asarray(rec.road.lane_offsets)
    changes = lane_changes(rec.times, kin.lane[:, e], kin.d[:, e], offsets)
    # A controller that decides lane changes marks their start itself (the decision instant,
    # before the first visible lateral motion): use its mark when one precedes the switch.
    begins = [ev["time_s"] for ev in events if ev["event"] == MANOEUVRE_START]
    for i, (start, end, a, b) in enumerate(changes):
        marks = [t for t in begins if t <= start + 1e-9 and (i == 0 or t > changes[i - 1][1])]
        if marks:
            changes[i] = (max(marks), end, a, b)
    for start, end, a, b in changes:
        events.append({"time_s": start, "vehicle": ego_id, "event": "lane_change_start",
                       "target_lane": paper_lane(b), "reason": f"from lane {paper_lane(a)}"})
        events.append({"time_s": end, "vehicle": ego_id, "event": "lane_change_end",
                       "target_lane": paper_lane(b)})
    return changes


def _emergency_steps(rec: RunRecord) -> tuple[int, np.ndarray]:
    """The number of emergency manoeuvres (the controller's ``emergency`` events) and the steps
    they cover, shape (T,)."""
    emergencies = [ev for ev in rec.log.events if ev["event"] == "emergency"]
    in_emergency = np.zeros(rec.times.shape, dtype=bool)
    ends = [float(ev["time_s"]) for ev in rec.log.events if ev["event"] == "emergency_end"]
    dt = float(rec.scenario.simulation.step_length_s)
    t_last = float(rec.times[-1]) if rec.times.size else 0.0
    for ev in emergencies:
        t0 = float(ev["time_s"])
        # until the return reached the lane centre (its clock slows at low speed: the
        # controller logs ``emergency_end`` whenever a return ends), else to the end of the
        # run: a return with no end was still under way when the run ended (its nominal
        # duration counted the rest of a slowed return as comfort-limit violations:
        # ``safety_slow_target`` seed 99, 5 steps); widened by EMERGENCY_MARGIN_STEPS for the
        # finite differences the executed dynamics come from
        t1 = min((t for t in ends if t >= t0), default=t_last)
        pad = EMERGENCY_MARGIN_STEPS * dt + 1e-9
        in_emergency |= (rec.times >= t0 - pad) & (rec.times <= t1 + pad)
    return len(emergencies), in_emergency


def _summary(rec: RunRecord, kin: Kinematics, ego: _Ego, gaps: _Gaps, n_sumo: int,
             dyn: _EgoDynamics, changes: list[tuple[float, float, int, int]]) -> dict[str, Any]:
    """summary.csv's row (:data:`SUMMARY_COLUMNS`)."""
    scenario = rec.scenario
    e = ego.index
    n_emergencies, in_emergency = _emergency_steps(rec)
    # the first lane change's plan: its duration and the shortest allowed
    planned = _first_lane_change_plan(rec.log.events)
    plan_ms = np.asarray(rec.log.plan_times_s) * 1e3
    own = np.asarray(rec.log.step_times_s)
    seen = np.asarray(rec.log.observe_times_s)
    n = min(own.size, seen.size)
    step_us = (own[-n:] + seen[-n:]) * 1e6 if own.size and seen.size else np.zeros(0)
    sim_time = float(rec.times[-1] - rec.times[0])
    return {
        "scenario": scenario.name,
        "seed": scenario.simulation.seed,
        "controller": rec.controller,
        "collisions": gaps.contacts,
        "lane_change_start_s": changes[0][0] if changes else "",
        "n_lane_changes": len(changes),
        "min_gap_m": _finite(gaps.min_gap_m),
        "min_ttc_s": _finite(gaps.min_ttc_s),
        "max_abs_lat_accel_mps2": float(np.max(np.abs(dyn.lat_accel))),
        "max_abs_lat_jerk_mps3": float(np.max(np.abs(dyn.lat_jerk))),
        "max_abs_yaw_rate_radps": float(np.max(np.abs(dyn.yaw_rate))),
        "max_abs_slip_deg": math.degrees(float(np.max(np.abs(dyn.slip)))),
        "max_abs_steer_deg": math.degrees(float(np.max(np.abs(dyn.steer_abs)))),
        "max_abs_steer_manoeuvre_deg": math.degrees(float(np.max(np.abs(dyn.steer_manoeuvre)))),
        "limit_violations": int(np.count_nonzero(dyn.violated)),
        "mean_speed_mps": float(np.mean(kin.speed[:, e])),
        "n_plans": len(plan_ms),
        "n_fallbacks": rec.log.n_fallbacks,
        "plan_time_median_ms": float(np.median(plan_ms)) if plan_ms.size else "",
        "plan_time_max_ms": float(np.max(plan_ms)) if plan_ms.size else "",
        "sim_time_s": sim_time,
        "wall_time_s": rec.wall_time_s,
        "real_time_factor": sim_time / rec.wall_time_s if rec.wall_time_s > 0 else "",
        "lane_change_end_s": changes[0][1] if changes else "",
        "collisions_sumo": n_sumo,
        "min_ttc_ssm_s": _finite(ssm_min_ttc(rec.sumo_dir)),
        "max_abs_accel_mps2": float(np.max(np.abs(kin.accel[:, e]))),
        "final_lane": paper_lane(int(kin.lane[-1, e])),
        "controller_step_median_us": float(np.median(step_us)) if step_us.size else "",
        "scenario_hash": scenario.digest(),
        "schema_version": SCHEMA_VERSION,
        "n_emergencies": n_emergencies,
        "limit_violations_outside_emergency": int(np.count_nonzero(dyn.violated
                                                                   & ~in_emergency)),
        "lc_duration_planned_s": planned[0] if planned else "",
        "lc_duration_shortest_s": planned[1] if planned else "",
        "max_road_excursion_m": road_excursion(rec, kin, ego),
    }


def road_excursion(rec: RunRecord, kin: Kinematics, ego: _Ego) -> float:
    """The farthest the ego's body reached over the road's edge [m], 0 when it stayed on the
    road: its lateral reach from the centre, half its width across and half its length along
    its heading relative to the road's, ``0.5 (w |cos(rel)| + l |sin(rel)|)``, against the
    outer lanes' far lines (their centre offsets -/+ half a lane width)."""
    e = ego.index
    offsets = rec.road.lane_offsets
    half_lane = 0.5 * rec.road.lane_width
    lo, hi = min(offsets) - half_lane, max(offsets) + half_lane
    rel = kin.heading[:, e] - kin.psi_r[:, e]
    reach = lateral_half_extent(ego.widths[e], ego.lengths[e], np.cos(rel), np.sin(rel))
    d = kin.d[:, e]
    over = np.maximum(d + reach - hi, lo - (d - reach))
    return float(max(np.max(over), 0.0))


def _trace(rec: RunRecord, kin: Kinematics, ego: _Ego, dyn: _EgoDynamics) -> pd.DataFrame:
    """trace.csv: every vehicle every step (:data:`TRACE_COLUMNS`), the ego's controller
    columns and dynamics on its rows."""
    T, N = kin.x.shape
    e = ego.index
    cols: dict[str, Any] = {
        "time_s": np.repeat(rec.times, N),
        "vehicle": np.tile(np.array(rec.ids, dtype=object), T),
        "role": np.tile(np.array(rec.roles, dtype=object), T),
        "x_m": kin.x.ravel(), "y_m": kin.y.ravel(), "heading_rad": kin.heading.ravel(),
        "speed_mps": kin.speed.ravel(), "accel_mps2": kin.accel.ravel(),
        "curvature_1pm": kin.curvature.ravel(), "yaw_rate_radps": kin.yaw_rate.ravel(),
        "s_m": kin.s.ravel(), "d_m": kin.d.ravel(), "angle_deg": kin.angle_deg.ravel(),
        "lane": paper_lane(kin.lane).ravel(), "sumo_lane_index": kin.sumo_lane.ravel(),
    }
    ego_rows = np.arange(T) * N + e
    steps = pd.DataFrame(rec.log.steps, columns=list(EGO_COLUMNS))
    for name in EGO_COLUMNS:
        column = np.full(T * N, None, dtype=object)
        values = steps[name].to_numpy(dtype=object)
        column[ego_rows[: len(values)]] = values
        cols[name] = column
    for name, values in (("lat_accel_mps2", dyn.lat_accel), ("lat_jerk_mps3", dyn.lat_jerk),
                         ("slip_deg", np.degrees(dyn.slip)),
                         ("steer_deg", np.degrees(dyn.steer_abs)),
                         ("steer_manoeuvre_deg", np.degrees(dyn.steer_manoeuvre))):
        column = np.full(T * N, np.nan)
        column[ego_rows] = values
        cols[name] = column
    for name in ("heading_rad", "planned_heading_rad"):  # one range everywhere: (-pi, pi]
        values = pd.to_numeric(pd.Series(cols[name]), errors="coerce").to_numpy(dtype=float)
        wrapped = wrap_angle(values)
        cols[name] = wrapped if name == "heading_rad" else np.array(
            [float(w) if np.isfinite(v) else None for v, w in zip(values, wrapped, strict=True)],
            dtype=object)
    return pd.DataFrame(cols, columns=list(TRACE_COLUMNS))
