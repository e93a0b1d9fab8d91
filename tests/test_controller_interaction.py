"""Issue 10's interaction in the controller (fake simulator, no SUMO): a neighbour signalling
a lane change counts in its target lane, and lane keeping keeps side clearance to a neighbour
that drifts over the line."""

from __future__ import annotations

import math

import numpy as np

from afep_sumo.control.afep import LATERAL_CLEARANCE_M, AfepController
from afep_sumo.control.observer import Observer
from afep_sumo.core.params import PlannerParams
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
