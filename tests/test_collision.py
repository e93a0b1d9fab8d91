"""A real collision in SUMO: the product's own contact check and SUMO's count must both see it.

The ego of the paper's Case 1 is driven by a forced controller (a :class:`Controller` that
ignores everything and pushes the ego along its lane centre at 8 m/s into the PV ahead, then
follows at the PV's speed so that the bodies stay in contact). Real SUMO through libsumo, the
real loop, observer, metrics and report writers; only the decision is forced.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

import afep_sumo.app.runner as runner
from afep_sumo.control.controller import Controller
from afep_sumo.report.metrics import build_reports
from afep_sumo.scenario.config import load_scenario
from afep_sumo.sim.adapter import Collision

pytestmark = pytest.mark.sumo

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "case1.toml"
RAM_SPEED = 8.0  # [m/s]
INNER_R = 65.5  # lane 2 centre radius [m]


class Ram(Controller):
    """Drives the ego along its lane circle at ``speed`` until ``until_s``, then at ``after``."""

    name = "ram"

    def __init__(self, params, *, speed: float, until_s: float, after: float) -> None:
        super().__init__(params)
        self.speed, self.until_s, self.after = speed, until_s, after

    def setup(self, sim, scene) -> None:
        sim.take_control(scene.ego.vid)

    def step(self, scene, sim) -> None:
        st = scene.ego.state
        v = self.speed if scene.time < self.until_s else self.after
        r = math.hypot(st.x, st.y)
        phi = math.atan2(st.y, st.x) + v * 0.1 / r
        sim.move(scene.ego.vid, r * math.cos(phi), r * math.sin(phi), phi + math.pi / 2, v)


def _run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, *, speed: float, until_s: float,
         after: float, name: str):
    scenario = load_scenario(CASE1, ["simulation.duration_s=3"])
    monkeypatch.setattr(runner, "make_controller",
                        lambda _name, params, **_kw: Ram(params, speed=speed, until_s=until_s,
                                                         after=after))
    records = []

    def capture(rec):
        records.append(rec)
        return build_reports(rec)

    monkeypatch.setattr(runner, "build_reports", capture)
    out = tmp_path / name
    runner.run(scenario, out, controller="afep")
    summary = pd.read_csv(out / "summary.csv").iloc[0]
    events = pd.read_csv(out / "events.csv")
    return scenario, summary, events, records[0]


@pytest.fixture(scope="module")
def rammed(tmp_path_factory: pytest.TempPathFactory):
    mp = pytest.MonkeyPatch()
    try:
        # at 1.3 s the ego is about 1 m into the PV; from then on it keeps the PV's speed
        yield _run(tmp_path_factory.mktemp("ram"), mp, speed=RAM_SPEED, until_s=1.3, after=2.0,
                   name="ram")
    finally:
        mp.undo()


def test_both_checks_report_one_collision(rammed) -> None:
    scenario, summary, events, _ = rammed
    assert summary["collisions"] == 1  # one lasting contact: one onset
    assert summary["collisions_sumo"] == 1
    assert summary["min_gap_m"] < 0.0  # the bodies overlap along the road
    own = events[events.event == "collision_own"]
    sumo = events[events.event == "collision_sumo"]
    assert len(own) == 1 and len(sumo) == 1
    assert own.iloc[0]["vehicle"] == sumo.iloc[0]["vehicle"] == "SV"
    assert own.iloc[0]["other"] == sumo.iloc[0]["other"] == "PV"
    # contact when the bumper gap closes: the centres are 10 deg apart on the 65.5 m circle,
    # minus a car length, closing at 8 - 2 m/s: 1.07 s, seen at the next 0.1 s step
    length = scenario.vtype_of(scenario.vehicles[0]).length_m
    t_contact = (INNER_R * math.radians(10.0) - length) / (RAM_SPEED - 2.0)
    assert t_contact == pytest.approx(1.07, abs=0.01)
    for t in (own.iloc[0]["time_s"], sumo.iloc[0]["time_s"]):
        assert t_contact <= t + 1e-9 <= t_contact + 0.1 + 1e-9


def test_no_contact_when_the_ego_keeps_its_distance(tmp_path, monkeypatch) -> None:
    # the same forced controller at the PV's own speed: the gap never closes
    _, summary, events, _ = _run(tmp_path, monkeypatch, speed=2.0, until_s=99.0, after=2.0,
                                 name="follow")
    assert summary["collisions"] == 0 and summary["collisions_sumo"] == 0
    assert summary["min_gap_m"] == pytest.approx(INNER_R * math.radians(10.0) - 5.0, abs=0.3)
    assert not events.event.isin(["collision_own", "collision_sumo"]).any()


def test_sumo_reports_are_deduplicated_per_pair(rammed) -> None:
    # The real run's record with SUMO's report list replaced: consecutive steps of one pair are
    # one collision, a report after a pause is a new one, pairs without the ego do not count.
    _, _, _, rec = rammed
    dt = rec.scenario.simulation.step_length_s
    t0 = 1.1
    reports = [Collision(round(t0 + k * dt, 9), "SV", "PV", "collision") for k in range(4)]
    reports += [Collision(round(t0 + 10 * dt, 9), "SV", "PV", "collision")]  # after a pause
    reports += [Collision(round(t0 + 12 * dt, 9), "SV", "PV", "collision")]  # one step missed
    reports += [Collision(t0, "IV", "RV", "collision")]  # not the ego
    reports += [Collision(round(t0 + k * dt, 9), "RV", "SV", "collision") for k in range(2)]
    rep = build_reports(replace(rec, sumo_collisions=reports))
    assert rep.summary["collisions_sumo"] == 4
    sumo = rep.events[rep.events.event == "collision_sumo"]
    assert sorted(zip(sumo.time_s.round(3), sumo.other, strict=True)) == [
        (1.1, "PV"), (1.1, "RV"), (2.1, "PV"), (2.3, "PV")]
    # with no report at all, SUMO's count is 0 while the own check still finds the contact
    rep = build_reports(replace(rec, sumo_collisions=[]))
    assert rep.summary["collisions_sumo"] == 0 and rep.summary["collisions"] == 1
