"""``simulation.ego_placement = "lane"``: the ego placed by its lane, its advance and its lateral
offset (``moveTo`` / ``setSpeed`` / ``setLateralLanePosition``) instead of ``moveToXY``, on real
SUMO. In Case 1 (a lane change into the outer lane and a junction crossing at 90 deg) it must
drive the very run ``moveToXY`` drives, and SUMO must hold the ego where it was commanded."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from afep_sumo.app.cli import main
from afep_sumo.sim import sumo

pytestmark = pytest.mark.sumo
CASE1 = Path(__file__).resolve().parents[1] / "scenarios" / "case1.toml"


def _run(out: Path, placement: str) -> Path:
    code = main(["run", str(CASE1), "--out", str(out), "--quiet",
                 "--set", f"simulation.ego_placement={placement}"])
    assert code == 0
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("placement")
    return {p: _run(base / p, p) for p in ("xy", "lane")}


def test_lane_placement_drives_the_run_moveToXY_drives(runs: dict[str, Path]) -> None:
    xy = pd.read_csv(runs["xy"] / "trace.csv")
    lane = pd.read_csv(runs["lane"] / "trace.csv")
    assert xy.shape == lane.shape
    numeric = [c for c in xy.columns if xy[c].dtype.kind in "fi"]
    np.testing.assert_allclose(lane[numeric].to_numpy(), xy[numeric].to_numpy(),
                               rtol=0.0, atol=1e-6)
    assert (runs["lane"] / "events.csv").read_text() == (runs["xy"] / "events.csv").read_text()
    ego = lane[lane.vehicle == "SV"]
    assert ego.sumo_lane_index.nunique() == 2  # the change into the other lane happened
    angles = np.degrees(np.arctan2(ego.y_m, ego.x_m)) % 360.0
    assert angles.max() > 90.5  # past the junction at 90 deg


def test_sumo_holds_the_ego_where_it_was_commanded(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """SUMO's own position of the ego (its getter, not the commanded pose the snapshot
    reports) after each step, against the front bumper commanded before it."""
    errors: list[float] = []
    original_step = sumo.SumoSimulator.step

    def step(self: sumo.SumoSimulator):  # type: ignore[no-untyped-def]
        wanted = dict(self._commanded)
        collisions = original_step(self)
        for vid, (xf, yf, *_rest) in wanted.items():
            x, y = self._api().vehicle.getPosition(vid)
            errors.append(math.hypot(x - xf, y - yf))
        return collisions

    monkeypatch.setattr(sumo.SumoSimulator, "step", step)
    _run(tmp_path / "lane", "lane")
    assert len(errors) > 300
    # a lateral offset on SUMO's polyline cannot reach every point beside a vertex: within
    # millimetres, and exact (to 0.1 mm) on most steps
    assert max(errors) < 0.005
    assert float(np.median(errors)) < 1e-4
