"""Issue 10's interaction in the controller (fake simulator, no SUMO): a neighbour signalling
a lane change counts in its target lane, and lane keeping keeps side clearance to a neighbour
that drifts over the line."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest

from afep_sumo.control.afep import LATERAL_CLEARANCE_M, STANDOFF_MARGIN_M, AfepController
from afep_sumo.control.controller import Mode
from afep_sumo.control.observer import Observer
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.planner import keep_lane_plan, shift_travel
from afep_sumo.core.quintic import rest_to_rest_share_time
from tests.fake_sim import FakeRing
from tests.test_controller import DT, PATH, R_IN, R_OUT, ROAD


class SignallingRing(FakeRing):
    """A fake whose vehicles in ``signals`` blink towards a side (+1 left, -1 right)."""

    def __init__(self, *args, signals: dict[str, int], **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.signals = signals

    def lateral_state(self, vids):
        return np.array([[0.0, float(self.signals.get(v, 0))] for v in vids])


def test_a_neighbour_signalling_into_the_ego_lane_is_its_front_vehicle() -> None:
    vehicles = {"SV": (1, 0.0, 5.0), "M": (0, 9.0, 3.0)}
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    quiet = obs.scene(SignallingRing((R_OUT, R_IN), DT, vehicles, "SV", signals={}))
    assert quiet.front is None and quiet.adjacent_leaders[0].vid == "M"
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    blinking = obs.scene(SignallingRing((R_OUT, R_IN), DT, vehicles, "SV", signals={"M": 1}))
    assert blinking.front is not None and blinking.front.vid == "M"
    assert blinking.front.merging_into == 1 and blinking.front.lanes() == (0, 1)


def _clearance(sim: FakeRing) -> float:
    """Side gap between the ego (inner lane) and the van (outer lane) [m] (both 1.8 m wide)."""
    r_ego = math.hypot(*sim._state["SV"][:2])
    r_van = math.hypot(*sim._state["VAN"][:2])
    return (r_van - r_ego) - 1.8


def test_lane_keeping_keeps_side_clearance_to_a_van_over_the_line() -> None:
    # the van's left edge 0.55 m over the line into the ego's lane, alongside at the same speed
    sim = FakeRing((R_OUT, R_IN), DT, {"SV": (1, 0.0, 5.0), "VAN": (0, 0.0, 5.0)},
                   controlled="SV")
    # d from the outer lane's centre, positive to the left: the line at 1.5 m, the van's
    # left edge at 1.5 + 0.55 m, so its centre at 1.15 m
    x, y = R_OUT - 1.15, 0.0
    sim._state["VAN"] = [x, y, math.pi / 2, 5.0]
    params = PlannerParams(u_b_threshold=1e9, desired_speed_mps=5.0)
    ctl = AfepController(params, path=PATH, rng=np.random.default_rng(0), dt=DT)
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    ctl.setup(sim, obs.scene(sim))
    before = _clearance(sim)
    gaps = []
    for _ in range(100):
        ctl.step(obs.scene(sim), sim)
        sim.step()
        gaps.append(_clearance(sim))
    assert before < 0.1  # the van leaves 5 cm when the ego is centred
    assert min(gaps[-30:]) >= LATERAL_CLEARANCE_M - 0.03  # the ego made room
    d = ctl.motion.d
    assert 3.0 < d <= 3.0 + 0.5 + 1e-9  # to the left, inside its own lane
    # gently: a lateral acceleration far inside the comfort limits
    assert abs(ctl.motion.d_ddot) < 0.1


def _run_up_trial(run_up_max_m: float) -> tuple[AfepController, list[float], list[float]]:
    """The ego (inner lane, 5 m/s) closes on a PV at 2 m/s, the outer lane empty; no lane
    change can be planned, because it would have to take at most 3 s (the steering limit
    needs 37 m of travel). Returns the controller, the bumper gaps to the PV and the ego's
    speeds, one per step over 40 s."""
    vehicles = {"SV": (1, 0.0, 5.0), "PV": (1, 12.0, 2.0)}
    sim = FakeRing((R_OUT, R_IN), DT, vehicles, controlled="SV")
    params = PlannerParams(desired_speed_mps=8.0, run_up_max_m=run_up_max_m,
                           lc_duration_max_s=3.0)
    ctl = AfepController(params, path=PATH, rng=np.random.default_rng(0), dt=DT)
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    ctl.setup(sim, obs.scene(sim))
    gaps, speeds = [], []
    for _ in range(400):
        scene = obs.scene(sim)
        ctl.step(scene, sim)
        sim.step()
        front = scene.front
        assert front is not None and front.vid == "PV"
        gaps.append((front.frenet.s - scene.ego.frenet.s) * (1 - scene.ref_curvature * 3.0)
                    - 5.0)
        speeds.append(ctl.motion.v)
    return ctl, gaps, speeds


def test_after_a_fallback_the_ego_holds_back_for_a_run_up() -> None:
    plain, gaps0, _ = _run_up_trial(0.0)
    ctl, gaps, speeds = _run_up_trial(25.0)
    assert plain.log.n_fallbacks > 0 and ctl.log.n_fallbacks > 0
    assert ctl.run_up is not None and ctl.run_up.front == "PV" and ctl.run_up.target == 0
    scene = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True).scene(
        FakeRing((R_OUT, R_IN), DT, {"SV": (1, 0.0, 2.0), "PV": (1, 12.0, 2.0)}, "SV"))
    extra = ctl._run_up_gap(scene)
    # 0.6 of the 37 m a 3 m shift needs at 2 deg, times (1 - v_PV / 8): 16.5 m
    assert shift_travel(3.0, PlannerParams()) == pytest.approx(
        math.sqrt(5.7735 * 3.0 * 2.7 / math.tan(math.radians(2.0))))
    v_pv = scene.front.state.speed
    assert v_pv == pytest.approx(2.0, abs=0.05)
    assert extra == pytest.approx(0.6 * shift_travel(3.0, PlannerParams()) * (1 - v_pv / 8.0))
    assert plain._run_up_gap(scene) == 0.0
    # the plain controller settles at the IDM gap, the run-up one that much further back
    assert np.mean(gaps0[-50:]) == pytest.approx(2.0 + 1.5 * 2.0, abs=0.6)
    assert np.mean(gaps[-50:]) > np.mean(gaps0[-50:]) + 0.8 * extra
    # gently, and never much slower than half the PV's speed
    accel = np.diff(speeds[50:]) / DT
    assert accel.min() >= -1.0 - 1e-6
    assert min(speeds[100:]) >= 0.5 * 2.0 - 0.15
    # it keeps trying the change it holds back for, also once U_b has fallen below its
    # threshold
    reasons = [e.get("reason", "") for e in ctl.log.events if e["event"] == "trigger"]
    assert sum(r.startswith("run-up") for r in reasons) > 0



def test_the_run_up_does_not_brake_during_an_emergency_return() -> None:
    """Holding back slows the ego, and the speed caps how fast an emergency return may turn
    the body back: the run-up waits while one is under way (a run-up that braked through a
    return left the ego's body in the other lane for seconds, and an HDV passing there hit
    it: ``safety_either_lane`` seed 32 with ``run_up_max_m = 6``)."""
    vehicles = {"SV": (1, 0.0, 5.0), "PV": (1, 12.0, 2.0)}
    sim = FakeRing((R_OUT, R_IN), DT, vehicles, controlled="SV")
    params = PlannerParams(desired_speed_mps=8.0, run_up_max_m=25.0, lc_duration_max_s=3.0)
    ctl = AfepController(params, path=PATH, rng=np.random.default_rng(0), dt=DT)
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    ctl.setup(sim, obs.scene(sim))
    for _ in range(300):  # settled in the run-up gap behind the PV
        ctl.step(obs.scene(sim), sim)
        sim.step()
    assert ctl.run_up is not None and ctl.lateral is None
    scene = ctl._with_own_state(obs.scene(sim))
    holding = copy.deepcopy(ctl)
    holding._keep_lane(scene)
    returning = copy.deepcopy(ctl)
    returning.lateral = keep_lane_plan(scene, PATH, params, reason="test", return_s=3.0)
    returning._keep_lane(scene)
    assert holding.motion.a < 0.05  # the run-up holds it at the PV's speed
    # the return speeds up as the plain IDM would (its gap is long), as fast as the jerk
    # limit lets it
    assert returning.motion.a == pytest.approx(
        max(ctl.motion.a, 0.0) + params.jerk_max_mps3 * DT, abs=1e-9)

def _reconsider_trial(gain: float) -> AfepController:
    """The ego (outer lane, 5 m/s) starts a change into the empty inner lane to pass a PV at
    2 m/s; 1 s into it, with the ego's centre still in its own lane, the PV signals into the
    inner lane itself."""
    vehicles = {"SV": (1, 0.0, 5.0), "PV": (1, 25.0, 2.0)}
    sim = SignallingRing((R_OUT, R_IN), DT, vehicles, "SV", signals={})
    params = PlannerParams(desired_speed_mps=8.0, reconsider_gain_mps=gain)
    ctl = AfepController(params, path=PATH, rng=np.random.default_rng(0), dt=DT)
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    ctl.setup(sim, obs.scene(sim))
    started = None
    for k in range(200):
        scene = obs.scene(sim)
        ctl.step(scene, sim)
        sim.step()
        if started is None and ctl.plan is not None:
            started = k
            assert ctl.plan.target_lane == 0 and ctl.lane == 1
        if started is not None and k == started + int(1.0 / DT):
            assert ctl.plan is not None and scene.ego.lane == 1  # still in its own lane
            sim.signals = {"PV": -1}
    assert started is not None
    return ctl


def test_a_change_is_taken_back_when_its_front_vehicle_moves_into_the_target_lane() -> None:
    ctl = _reconsider_trial(1.0)
    events = [e for e in ctl.log.events if e["event"] == "reconsider"]
    assert len(events) == 1
    # the lane it leaves is free (v_des 8 m/s); the target now has the PV at 2 m/s
    assert events[0]["target_lane"] == 2 and "8.00 m/s" in events[0]["reason"]
    v_target = float(events[0]["reason"].split("lane 1 ")[1].split(" m/s")[0])
    assert v_target == pytest.approx(2.0, abs=0.1)
    # it went back: the plan (or the lane it ended in) is the outer lane again
    assert ctl.lane == 1 and (ctl.plan is None or ctl.plan.target_lane == 1)
    assert ctl.motion.d > 2.9  # back on the outer lane's centre (d = 3 m)
    # switched off, the change goes on into the inner lane behind the PV
    plain = _reconsider_trial(0.0)
    assert not [e for e in plain.log.events if e["event"] == "reconsider"]
    assert plain.lane == 0 or (plain.plan is not None and plain.plan.target_lane == 0)


def _courtesy_trial(m_angle_deg: float, m_speed: float, *, yield_decel: float = 2.0,
                    m_offset_m: float | None = None, yield_max_s: float = 4.0,
                    steps: int = 30, quiet: tuple[float, float] | None = None) -> list[float]:
    """The ego (inner lane, 7 m/s, no lane change wanted) and a vehicle M in the outer lane,
    ``m_angle_deg`` ahead at ``m_speed``, signalling into the ego's lane for the whole trial
    (``m_offset_m``: M's centre that far from the outer lane's centre towards the ego, else on
    it; ``quiet``: a time window [s] in which M does not signal). Returns the ego's speeds,
    one per step (``steps`` of them, 3 s by default)."""
    vehicles = {"SV": (1, 0.0, 7.0), "M": (0, m_angle_deg, m_speed)}
    sim = SignallingRing((R_OUT, R_IN), DT, vehicles, "SV", signals={"M": 1})
    if m_offset_m is not None:
        a = math.radians(m_angle_deg)
        r = R_OUT - m_offset_m
        sim._state["M"] = [r * math.cos(a), r * math.sin(a), a + math.pi / 2, m_speed]
    params = PlannerParams(u_b_threshold=1e9, desired_speed_mps=8.0,
                           merge_yield_decel_mps2=yield_decel, merge_yield_max_s=yield_max_s)
    ctl = AfepController(params, path=PATH, rng=np.random.default_rng(0), dt=DT)
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    ctl.setup(sim, obs.scene(sim))
    speeds = []
    for k in range(steps):
        if quiet is not None:
            sim.signals["M"] = 0 if quiet[0] <= k * DT < quiet[1] else 1
        ctl.step(obs.scene(sim), sim)
        sim.step()
        speeds.append(ctl.motion.v)
    return speeds


def _hardest_braking(speeds: list[float]) -> float:
    return -min(np.diff([7.0, *speeds])) / DT


def test_a_vehicle_that_only_signals_into_the_ego_lane_gets_a_courtesy_not_a_stop() -> None:
    # M 7 m ahead (centre to centre, about 2 m bumper to bumper) at 5 m/s: followed like a
    # leader, it makes the ego brake at about 4 m/s^2 to below half M's speed, for a car that
    # is still in its own lane
    plain = _courtesy_trial(6.0, 5.0, yield_decel=0.0)
    assert _hardest_braking(plain) > 3.5 and min(plain) < 2.5
    # the courtesy: at most merge_yield_decel_mps2, and not below M's speed
    polite = _courtesy_trial(6.0, 5.0)
    assert _hardest_braking(polite) <= 2.0 + 1e-9
    assert min(polite) >= 5.0 - 2.0 * DT
    assert polite[-1] < 6.0  # it did ease off


def test_a_signalling_vehicle_alongside_is_passed_not_braked_for() -> None:
    speeds = _courtesy_trial(1.0, 5.0)
    assert min(np.diff([7.0, *speeds])) >= -1e-9  # no braking at all


def test_a_courtesy_ends_when_the_vehicle_keeps_signalling_without_changing() -> None:
    # M 10 deg ahead (about 11 m centre to centre) at 5 m/s signals for 8 s and never moves
    # over (a SUMO driver that wants the lane for speed and finds no gap it likes)
    endless = _courtesy_trial(10.0, 5.0, yield_max_s=3600.0, steps=80)
    assert max(endless[30:]) < 5.05  # without a limit: held at M's speed while it signals
    limited = _courtesy_trial(10.0, 5.0, yield_max_s=2.0, steps=80)
    assert limited[:20] == pytest.approx(endless[:20], abs=1e-12)  # the same 2 s courtesy
    assert limited[20] > limited[19] and limited[-1] > 7.5  # then it is passed
    assert _hardest_braking(limited) <= 2.0 + 1e-9


def test_a_new_signal_gets_a_courtesy_of_its_own() -> None:
    # M signals, stops at 1.5 s (the ego speeds up again), signals again from 2.5 s: the
    # ego eases off again although the first courtesy began more than 2 s before
    speeds = _courtesy_trial(10.0, 5.0, yield_max_s=2.0, steps=45, quiet=(1.5, 2.5))
    assert speeds[24] > speeds[14] + 0.1  # free while M is quiet
    assert min(speeds[26:]) < speeds[24] - 0.3  # yielded to again
    assert _hardest_braking(speeds) <= 2.0 + 1e-9


def test_once_its_body_is_over_the_line_it_is_followed_as_hard_as_safety_needs() -> None:
    # M's centre 1.0 m towards the ego: its 1.8 m body reaches 0.4 m over the line
    speeds = _courtesy_trial(6.0, 5.0, m_offset_m=1.0)
    assert _hardest_braking(speeds) > 3.5 and min(speeds) < 2.5


class TurnedRing(FakeRing):
    """A fake whose vehicles in ``turn`` keep their body turned by that angle [rad] against
    the road while they drive round their circle (SUMO turns a slow vehicle changing lanes in
    the sublane model by 14-20 deg)."""

    def __init__(self, *args, turn: dict[str, float], **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.turn = turn
        self._apply_turn()

    def _apply_turn(self) -> None:
        for vid, err in self.turn.items():
            x, y, _, v = self._state[vid]
            self._state[vid][2] = math.atan2(y, x) + math.pi / 2 + err

    def step(self):
        out = super().step()
        self._apply_turn()
        return out


def _body_contacts(sim: FakeRing, a: str, b: str, margin: float = 0.0) -> bool:
    """Whether the bodies of ``a`` and ``b`` come closer than ``2 margin`` [m]."""
    from afep_sumo.core.safety import rectangles_overlap

    (xa, ya, ha, _), (xb, yb, hb, _) = sim._state[a], sim._state[b]
    la, wa = sim.dimensions(a)
    lb, wb = sim.dimensions(b)
    return bool(rectangles_overlap((xa, ya), ha, la, wa, (xb, yb), hb, lb, wb, margin=margin))


def test_the_rear_corner_of_a_slow_vehicle_leaving_the_lane_is_followed_not_hit() -> None:
    """The stress family's mechanism (12 contact runs of 132 before the fix): a PV at 0.9 m/s
    changing out of the ego's lane, its centre over the line (0.72 m from the outer lane's
    centre, 0.78 m short of the line) but its body turned 16 deg away, so its rear corner
    reaches 0.8 m back into the ego's lane. The ego must not pass its corner: it follows the
    PV, or makes side room within its lane (the nudge) and passes with the clearance."""
    err = math.radians(-16.0)  # turned to the right, away from the ego (inner lane, left)
    sim = TurnedRing((R_OUT, R_IN), DT, {"SV": (1, 0.0, 4.0), "PV": (0, 8.0, 0.9)},
                     controlled="SV", turn={"PV": err})
    a = math.atan2(sim._state["PV"][1], sim._state["PV"][0])
    r = R_OUT - 0.72
    sim._state["PV"][:2] = [r * math.cos(a), r * math.sin(a)]
    sim._apply_turn()
    # its corner 0.72 + 0.5 (1.8 cos 16 + 5 sin 16) = 2.28 m from the outer lane's centre, past
    # the ego's right edge at 3 - 0.9 = 2.1 m: a centred ego that drove on would touch it
    reach = 0.72 + 0.5 * (1.8 * math.cos(err) + 5.0 * abs(math.sin(err)))
    assert reach > 3.0 - 0.9 + 0.1
    params = PlannerParams(u_b_threshold=1e9, desired_speed_mps=8.0)
    ctl = AfepController(params, path=PATH, rng=np.random.default_rng(0), dt=DT)
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    ctl.setup(sim, obs.scene(sim))
    close = 0
    for _ in range(150):
        ctl.step(obs.scene(sim), sim)
        sim.step()
        close += _body_contacts(sim, "SV", "PV", margin=0.1)
    assert close == 0  # never nearer than 0.2 m
    assert abs(ctl.motion.d - 3.0) <= 0.5 + 1e-9  # inside its own lane


def _lane_keeping_from(vehicles: dict[str, tuple[int, float, float]], params: PlannerParams,
                       d: float, v: float, d_dot: float, steps: int):
    """Lane keeping on the fake ring from the ego's state set to offset ``d`` (from the inner
    lane's centre), speed ``v`` and lateral speed ``d_dot``: the controller, the ego's
    ``TraceDynamics`` over the steps (the manoeuvre steering against the inner lane's
    curvature) and its speeds."""
    from afep_sumo.control.afep import EgoMotion
    from afep_sumo.core.dynamics import global_trajectory_dynamics

    sim = FakeRing((R_OUT, R_IN), DT, vehicles, controlled="SV")
    ctl = AfepController(params, path=PATH, rng=np.random.default_rng(0), dt=DT)
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    ctl.setup(sim, obs.scene(sim))
    ctl.motion = EgoMotion(ctl.motion.s, 3.0 + d, v, 0.0, d_dot, 0.0)
    t, x, y, speeds = [], [], [], []
    for _ in range(steps):
        ctl.step(obs.scene(sim), sim)
        sim.step()
        t.append(sim.time)
        x.append(sim._state["SV"][0])
        y.append(sim._state["SV"][1])
        speeds.append(sim._state["SV"][3])
    dyn = global_trajectory_dynamics(t, x, y, params, kappa_road=1.0 / R_IN).dynamics
    return ctl, dyn, np.asarray(speeds)


def test_lane_keeping_braking_hard_keeps_the_path_within_the_steering_limit() -> None:
    """An ego a few cm off its lane centre with 2 cm/s of lateral speed brakes from 4.7 m/s
    behind a stopped vehicle. Lane keeping's lateral law is in arc length, so braking does not
    bend the path: under a law in time the lateral speed outlived the forward speed and the
    manoeuvre steering reached 3.6 deg (a stress family, ``docs/safety.md``)."""
    params = PlannerParams(u_b_threshold=1e9)
    _, dyn, v = _lane_keeping_from({"SV": (1, 0.0, 4.7), "PV": (1, 7.0, 0.0)}, params,
                                   d=0.046, v=4.7, d_dot=-0.02, steps=60)
    assert min(v) < 0.5  # it did brake to (almost) a stop
    moving = v >= 1.0  # the reports' STEER_MIN_SPEED_MPS
    worst = np.degrees(np.max(np.abs(dyn.steer_manoeuvre[moving])))
    assert worst <= params.delta_max_deg


def test_lane_keeping_back_to_the_centre_from_far_off_keeps_within_the_steering_limit() -> None:
    """0.4 m off its lane centre at 2 m/s (as after a nudge for a van that has gone): the law
    alone would bend the path by 0.4 / 2^2 = 0.1 1/m (15 deg of steering); the bound holds the
    added curvature to half the steering limit's, and the ego still reaches the centre."""
    params = PlannerParams(u_b_threshold=1e9, desired_speed_mps=2.0)
    ctl, dyn, _ = _lane_keeping_from({"SV": (1, 0.0, 2.0)}, params, d=0.4, v=2.0, d_dot=0.0,
                                     steps=400)
    # one step of rounding in the finite differences on top of the bound's half limit
    worst = np.degrees(np.max(np.abs(dyn.steer_manoeuvre[2:-2])))
    assert worst <= 0.5 * params.delta_max_deg + 0.1
    assert abs(ctl.motion.d - 3.0) < 0.01


# ------------------------------------------------------------------ standing vehicles
def _standoff_trial(vehicles: dict[str, tuple[int, float, float]], params: PlannerParams,
                    steps: int, signals: dict[str, int] | None = None
                    ) -> tuple[AfepController, list[float], list[float]]:
    """The ego "SV" in the inner lane behind "PV"; returns the controller, the bumper gaps
    to PV along the inner lane and the ego's speeds, one per step."""
    sim = SignallingRing((R_OUT, R_IN), DT, vehicles, "SV", signals=signals or {})
    ctl = AfepController(params, path=PATH, rng=np.random.default_rng(0), dt=DT)
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    ctl.setup(sim, obs.scene(sim))
    gaps, speeds = [], []
    for _ in range(steps):
        scene = obs.scene(sim)
        ctl.step(scene, sim)
        sim.step()
        pv = sim._state["PV"]
        sv = sim._state["SV"]
        da = (math.atan2(pv[1], pv[0]) - math.atan2(sv[1], sv[0])) % (2 * math.pi)
        gaps.append(da * R_IN - 5.0)
        speeds.append(ctl.motion.v)
    return ctl, gaps, speeds


#: The outer lane too dense to change into: a stream at 5 m/s, 7.5 m centre to centre.
STREAM = {f"Q{k}": (0, 360.0 * k / 57, 5.0) for k in range(57)}


@pytest.mark.parametrize("v_pv", [0.0, 0.5])
def test_behind_a_standing_or_crawling_vehicle_the_ego_stops_far_enough_back_to_pull_out(
        v_pv: float) -> None:
    """Within the 2 deg steering limit a change needs 37 m of road, 60 % of it still behind
    a car of the ego's width: stopped at IDM's 2 m the ego could never pull out. With the
    other lane too dense to enter it stands off (the road to clear the PV, less what a
    crawling PV moves on, plus what the plan's gap to it asks), and it does not brake below
    a crawling PV's speed to open the gap."""
    vehicles = {"SV": (1, 0.0, 6.0), "PV": (1, 45.0, v_pv), **STREAM}
    params = PlannerParams(desired_speed_mps=8.0)
    plain, gaps0, _ = _standoff_trial(vehicles, replace(params, standoff_below_mps=0.0), 300)
    ctl, gaps, speeds = _standoff_trial(vehicles, params, 300)
    assert plain.mode is Mode.KEEP_LANE and ctl.mode is Mode.KEEP_LANE  # no change possible
    assert ctl.standoff is not None and not ctl.standoff.wanted and ctl.standoff.lane == 0
    share = (0.9 + 0.9 + LATERAL_CLEARANCE_M) / 3.0
    clear = rest_to_rest_share_time(share) * shift_travel(3.0, params)
    assert clear == pytest.approx(22.3, abs=0.1)
    v_ref = 5.0  # the stream's speed (its leader limits the lane's reference)
    extra = clear * (1.0 - v_pv / v_ref) + 0.3 + 0.5 * v_ref + STANDOFF_MARGIN_M
    assert np.mean(gaps0[-20:]) == pytest.approx(2.0 + 1.5 * v_pv, abs=0.6)
    assert np.mean(gaps[-20:]) == pytest.approx(np.mean(gaps0[-20:]) + extra, abs=1.5)
    assert min(speeds[150:]) >= v_pv - 0.05  # the gap is not opened by crawling
    # braking for it no harder than IDM's comfortable deceleration
    assert -min(np.diff([6.0, *speeds])) / DT <= params.idm_decel_mps2 + 1e-6


@pytest.mark.parametrize("safe", [False, True])
def test_the_gap_to_a_crawling_vehicle_is_not_opened_by_crawling(safe: bool) -> None:
    """Caught 14 m behind a PV crawling at 0.5 m/s, the other lane unsafe (a dense stream) or
    safe (empty, but every change fails on the PV): the standoff never brakes the ego below
    the PV's speed (no undershoot either), so the gap stays. A gap opened by crawling at half
    its speed was cut into by dense traffic (`safety_crowd`) and left the ego crawling where
    trucks behind it pulled out to pass, their rear corners sweeping over it
    (`stress_trucks_idm`: 10 contact runs in 300 against 4)."""
    angle = math.degrees((14.0 + 5.0) / R_IN)
    vehicles = {"SV": (1, 0.0, 0.5), "PV": (1, angle, 0.5), **({} if safe else STREAM)}
    ctl, gaps, speeds = _standoff_trial(vehicles, PlannerParams(desired_speed_mps=8.0), 100)
    assert ctl.standoff is not None and ctl.standoff.wanted is safe
    assert (ctl.log.n_fallbacks > 0) is safe
    assert min(speeds) >= 0.5 - 0.02  # (the observed speed of the PV: 0.489)
    assert gaps[-1] == pytest.approx(gaps[0], abs=0.3)


def test_a_standing_vehicle_ahead_is_passed_while_the_ego_still_has_speed() -> None:
    """The other lane is free: the change is planned before the PV repels (eq. 24's U_b
    condition is left out behind a stood-off vehicle), while the ego still has its speed.
    Without the standoff the trigger waits for U_b, the change no longer fits, and the ego
    ends up stopped behind the PV."""
    vehicles = {"SV": (1, 0.0, 6.0), "PV": (1, 40.0, 0.0)}
    params = PlannerParams(desired_speed_mps=8.0)
    plain, _, speeds0 = _standoff_trial(vehicles, replace(params, standoff_below_mps=0.0),
                                        250)
    ctl, _, speeds = _standoff_trial(vehicles, params, 250)
    assert not [e for e in plain.log.events if e["event"] == "manoeuvre_start"]
    assert speeds0[-1] < 0.1
    starts = [e for e in ctl.log.events if e["event"] == "manoeuvre_start"]
    triggers = [e for e in ctl.log.events if e["event"] == "trigger"]
    assert starts and triggers[0]["reason"].startswith("standoff, ")
    assert starts[0]["time_s"] < 1.0
    assert ctl.lane == 0 and speeds[-1] > 5.0


def test_from_rest_behind_a_standing_vehicle_the_change_is_planned_in_the_arc_form() -> None:
    """Stopped 30 m behind a standing PV (about its standoff), the other lane free: the time
    form's d(t) has no speed to spread its path over (from rest its curvature is unbounded),
    so a change from below arc_below_mps is planned in the arc form; it fits the limits and
    clears the PV."""
    gap_deg = math.degrees((30.0 + 5.0) / R_IN)
    vehicles = {"SV": (1, 0.0, 0.0), "PV": (1, gap_deg, 0.0)}
    params = PlannerParams(desired_speed_mps=8.0)
    outcomes = {}
    for name, p in (("timed", replace(params, arc_below_mps=0.0)), ("default", params)):
        sim = FakeRing((R_OUT, R_IN), DT, vehicles, controlled="SV")
        ctl = AfepController(p, path=PATH, rng=np.random.default_rng(0), dt=DT)
        obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
        ctl.setup(sim, obs.scene(sim))
        scene = ctl._with_own_state(obs.scene(sim))
        assert scene.ego.frenet.s_dot == 0.0
        ctl._start_lane_change(scene, 0)
        outcomes[name] = ctl
    assert outcomes["timed"].plan is None and outcomes["timed"].log.n_fallbacks == 1
    plan = outcomes["default"].plan
    assert plan is not None and plan.lat_span == plan.lat_span  # the arc form
    starts = [e for e in outcomes["default"].log.events if e["event"] == "manoeuvre_start"]
    assert starts[0]["reason"].endswith("arc form")
    # a re-plan of an arc plan stays in the arc form (its continuation is the same curve)
    fast = replace(scene, ego=replace(scene.ego, frenet=replace(scene.ego.frenet, s_dot=3.0)))
    assert outcomes["default"]._form_for(fast, params, plan).lateral_profile == "arc"
    assert outcomes["default"]._form_for(fast, params, None).lateral_profile == "time"


def test_a_slow_vehicle_merging_from_the_other_lane_is_not_stood_off() -> None:
    """A crawling vehicle in the other lane that signals into the ego's is the scene's front
    vehicle (a courtesy's, see ``_follow``: yielded to for ``merge_yield_max_s``, then
    passed), but it does not block the ego's lane: no standoff (one held the ego at its
    speed for 20 s in ``safety_crowd`` seed 112)."""
    vehicles = {"SV": (1, 0.0, 3.0), "PV": (0, 8.0, 0.6)}
    params = PlannerParams(desired_speed_mps=8.0)
    ctl, _, speeds = _standoff_trial(vehicles, params, 60, signals={"PV": 1})
    _, _, plain = _standoff_trial(vehicles, replace(params, standoff_below_mps=0.0), 60,
                                  signals={"PV": 1})
    assert ctl.standoff is None
    assert speeds == plain and speeds[-1] > 2.0
