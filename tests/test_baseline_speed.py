"""SUMO's own model driving the baseline ego: its ground speed against the desired speed.

Lane positions and speeds on the ring are in SUMO's centreline units, which differ by lane: the
desired speed converted at the start lane only drove the baseline ego 68.5 / 65.5 = 1.046
times too fast in the outer lane (docs/safety.md). ``SumoSimulator`` sets its maximum speed
again in the units of every lane it changes into.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from afep_sumo.app.cli import main

pytestmark = pytest.mark.sumo

PASS_FREE = """
[scenario]
name = "pass_free"
description = "SUMO's ego passes a slow PV into the outer lane, then drives free"
network = "ring"
[simulation]
step_length_s = 0.1
duration_s = 30.0
seed = 0
[hdv]
car_following_model = "Krauss"
lane_change = false
keep_initial_speed = true
[hdv.car_following]
sigma = 0.0
tau = 1.0
[[vehicles]]
id = "SV"
role = "ego"
lane = 2
angle_deg = 0.0
speed_mps = 8.0
[[vehicles]]
id = "PV"
role = "PV"
lane = 2
angle_deg = 20.0
speed_mps = 2.0
[planner]
desired_speed_mps = 8.0
"""


def _ego(tmp_path: Path) -> pd.DataFrame:
    scenario = tmp_path / "pass_free.toml"
    scenario.write_text(PASS_FREE)
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--controller", "sumo", "--out", str(out),
                 "--quiet"]) == 0
    trace = pd.read_csv(out / "trace.csv")
    return trace[trace.role == "ego"]


def test_the_baseline_ego_drives_at_the_desired_ground_speed_in_either_lane(
        tmp_path: Path) -> None:
    ego = _ego(tmp_path)
    inner, outer = ego[ego.lane == 2], ego[ego.lane == 1]
    assert inner.speed_mps.max() == pytest.approx(8.0, abs=0.05)  # its start lane: right
    assert len(outer) > 100  # it passed the PV and drove on in the outer lane
    assert outer.speed_mps.tail(50).mean() == pytest.approx(8.0, abs=0.05)
