"""A finished run reopens in SUMO: ``sumo -c RUN/sumo/run.sumocfg`` reproduces its trajectories.

Real SUMO (the ``sumo`` binary of the eclipse-sumo wheel, no Python in the loop) replays the
run from the files in ``sumo/``: the HDVs driven again by SUMO from the same inputs and seed,
the controlled ego by SUMO's fcd-replay device. Every vehicle must stay within 0.1 m of the
run, and no file may name the staging directory the run was assembled in.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from afep_sumo.app.cli import main
from afep_sumo.sim.network import find_sumo_binary
from afep_sumo.sim.replay import max_deviation, read_fcd_positions

REPO = Path(__file__).resolve().parents[1]
TOLERANCE_M = 0.1

pytestmark = pytest.mark.sumo


def _replay(run_dir: Path) -> subprocess.CompletedProcess[str]:
    meta = json.loads((run_dir / "run.json").read_text())
    cmd = meta["replay_command"]
    assert cmd == ["sumo", "-c", "sumo/run.sumocfg"]
    return subprocess.run([find_sumo_binary("sumo"), *cmd[1:]], cwd=run_dir,
                          capture_output=True, text=True, timeout=120)


def _no_staging_anywhere(run_dir: Path) -> None:
    for path in run_dir.rglob("*"):
        if path.is_file() and path.suffix != ".gz":
            assert ".staging" not in path.read_text(errors="replace"), path


@pytest.mark.parametrize("scenario,controller,args", [
    ("case2.toml", "afep", ["--set", "simulation.duration_s=16"]),  # lane change from 4 s
    # SUMO's ego changes lanes at 5.5 s, and its maximum speed is set again then (TraCI)
    ("case2.toml", "sumo", ["--set", "simulation.duration_s=16"]),
    ("random_traffic.toml", "afep", ["--seed", "3", "--set", "simulation.duration_s=15"]),
    ("random_traffic.toml", "sumo", ["--seed", "3", "--set", "simulation.duration_s=15"]),
])
def test_replay_reproduces_every_trajectory(scenario: str, controller: str, args: list[str],
                                            tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    assert main(["run", str(REPO / "scenarios" / scenario), "--controller", controller,
                 "--out", str(run_dir), "--quiet", "--outputs", "all", *args]) == 0
    _no_staging_anywhere(run_dir)
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["sumo_command"] == ["sumo", "-c", "sumo/live.sumocfg"]
    proc = _replay(run_dir)
    assert proc.returncode == 0, proc.stderr
    live, replayed = run_dir / "sumo" / "fcd.xml", run_dir / "sumo" / "replay.fcd.xml"
    deviation = max_deviation(live, replayed)
    n_vehicles = len(pd.read_csv(run_dir / "trace.csv").vehicle.unique())
    assert len(deviation) == n_vehicles
    assert max(deviation.values()) <= TOLERANCE_M, sorted(deviation.items(), key=lambda x: -x[1])
    if scenario == "case2.toml":  # the replayed ego did change lanes
        trace = pd.read_csv(run_dir / "trace.csv")
        assert trace[trace.role == "ego"].lane.nunique() == 2


def test_replay_of_a_batch_default_run_matches_its_trace(tmp_path: Path) -> None:
    """The batch default writes no fcd and compresses: the replay still holds (the ego's
    trajectory alone is recorded, gzipped) and matches the run's trace."""
    run_dir = tmp_path / "run"
    assert main(["run", str(REPO / "scenarios" / "case2.toml"), "--out", str(run_dir),
                 "--quiet", "--outputs", "trace,gz", "--set", "simulation.duration_s=12"]) == 0
    names = {p.name for p in (run_dir / "sumo").iterdir()}
    assert "fcd.xml" not in names and "fcd.xml.gz" not in names and "ssm.xml.gz" not in names
    assert {"ego.replay.xml.gz", "ring.net.xml.gz", "run.sumocfg"} <= names
    assert (run_dir / "trace.csv.gz").is_file() and not (run_dir / "trace.csv").exists()
    assert _replay(run_dir).returncode == 0
    replayed = read_fcd_positions(run_dir / "sumo" / "replay.fcd.xml.gz")
    trace = pd.read_csv(run_dir / "trace.csv.gz")
    lengths = {"SV": 5.0, "PV": 5.0, "IV": 5.0, "RV": 5.0}
    worst = 0.0
    for row in trace.itertuples():
        key = (f"{row.time_s:.2f}", row.vehicle)
        fx, fy = replayed[key]
        half = 0.5 * lengths[row.vehicle]  # trace: centre; fcd: front bumper
        x = row.x_m + half * math.cos(row.heading_rad)
        y = row.y_m + half * math.sin(row.heading_rad)
        worst = max(worst, math.hypot(fx - x, fy - y))
    assert worst <= TOLERANCE_M
    assert np.isfinite(worst)
