"""Runs that fail, on real SUMO: exit 1, one line on stderr, nothing published, nothing left.

Each test breaks one thing of a real Case 1 run: the controller raises part-way, SUMO loses a
vehicle part-way, SUMO does not insert a vehicle, SUMO does not start. Then the batch's own
failure paths: a second batch on a directory another batch holds, a dask run past its time
limit, a dask scheduler that cannot be reached.
"""

from __future__ import annotations

import fcntl
import re
from pathlib import Path

import pandas as pd
import pytest

import afep_sumo.app.runner as runner
from afep_sumo.app.cli import main
from afep_sumo.control.controller import SumoController
from afep_sumo.errors import SimulationError
from afep_sumo.sim.sumo import SumoSimulator

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "case1.toml"


def _scenario(tmp_path: Path, duration_s: float = 3.0) -> Path:
    path = tmp_path / "case1.toml"
    path.write_text(CASE1.read_text().replace("duration_s = 40.0", f"duration_s = {duration_s}"))
    return path


class _FailsAt(SumoController):
    """SUMO drives the ego; at ``at_s`` the controller does ``action(sim)``."""

    def __init__(self, params, at_s, action) -> None:
        super().__init__(params)
        self.at_s, self.action = at_s, action

    def step(self, scene, sim) -> None:
        super().step(scene, sim)
        if scene.time >= self.at_s - 1e-9:
            self.action(sim)


def _use(monkeypatch: pytest.MonkeyPatch, at_s: float, action) -> None:
    monkeypatch.setattr(runner, "make_controller",
                        lambda _name, params, **_kw: _FailsAt(params, at_s, action))


def _fails_cleanly(tmp_path: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> str:
    scenario = _scenario(tmp_path)
    out = tmp_path / "out"
    code = main(["run", str(scenario), "--controller", "sumo", "--out", str(out), "--quiet",
                 *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1 and err[0].startswith("afep-sumo: run failed: "), err
    assert "Traceback" not in err[0]
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["case1.toml"]  # no staging left
    return err[0]


@pytest.mark.sumo
def test_controller_exception_part_way(tmp_path, monkeypatch, capsys) -> None:
    def boom(sim):
        raise ZeroDivisionError("the controller divided by zero")

    _use(monkeypatch, 1.0, boom)
    line = _fails_cleanly(tmp_path, capsys)
    assert "at t=1.0s" in line and "ZeroDivisionError: the controller divided by zero" in line


@pytest.mark.sumo
def test_controller_exception_is_a_simulation_error(tmp_path, monkeypatch) -> None:
    from afep_sumo.scenario.config import load_scenario

    def boom(sim):
        raise RuntimeError("boom")

    _use(monkeypatch, 0.5, boom)
    with pytest.raises(SimulationError, match=r"run failed at t=0\.5s: RuntimeError: boom"):
        runner.run(load_scenario(_scenario(tmp_path)), tmp_path / "out", controller="sumo")
    assert not (tmp_path / "out").exists()


@pytest.mark.sumo
def test_sumo_loses_a_vehicle_part_way(tmp_path, monkeypatch, capsys) -> None:
    import libsumo

    # removed during the step from 1.5 s: found missing in the state of 1.6 s
    _use(monkeypatch, 1.5, lambda sim: libsumo.vehicle.remove("PV"))
    line = _fails_cleanly(tmp_path, capsys)
    assert line.endswith("vehicles left the simulation at t=1.6s: ['PV']")


@pytest.mark.sumo
def test_vehicle_not_inserted(tmp_path, monkeypatch, capsys) -> None:
    real = SumoSimulator._routes_xml

    def routes(self):  # the PV departs at 30 s (listed last: SUMO wants departures sorted)
        vtypes, xml, ego = real(self)
        pv = re.search(r'  <vehicle id="PV" [^\n]*\n', xml).group(0)
        xml = xml.replace(pv, "").replace("</routes>", pv.replace('depart="0"', 'depart="30"')
                                          + "</routes>")
        return vtypes, xml, ego

    monkeypatch.setattr(SumoSimulator, "_routes_xml", routes)
    line = _fails_cleanly(tmp_path, capsys)
    assert line.endswith("SUMO did not insert PV")


@pytest.mark.sumo
def test_sumo_does_not_start(tmp_path, monkeypatch, capsys) -> None:
    real = SumoSimulator.command_line
    monkeypatch.setattr(SumoSimulator, "command_line",
                        lambda self: [*real(self), "--no-such-option", "1"])
    line = _fails_cleanly(tmp_path, capsys)
    assert "SUMO did not start" in line


def test_a_second_batch_on_a_held_directory_is_refused(tmp_path, capsys) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "runs.csv").write_text("kept\n")
    with open(out / ".batch.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        code = main(["batch", str(_scenario(tmp_path)), "--seeds", "0:2", "--controller", "sumo",
                     "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0] == f"afep-sumo: --out: {out}: another batch is writing to it"
    assert (out / "runs.csv").read_text() == "kept\n"
    assert sorted(p.name for p in out.iterdir()) == [".batch.lock", "runs.csv"]


@pytest.mark.sumo
def test_a_second_batch_on_the_same_directory_replaces_it_whole(tmp_path) -> None:
    scenario = _scenario(tmp_path, 1.0)
    out = tmp_path / "out"
    args = ["batch", str(scenario), "--controller", "sumo", "--jobs", "1", "--out", str(out),
            "--quiet"]
    assert main([*args, "--seeds", "0:2"]) == 0
    first = (out / "runs" / "case1" / "sumo" / "seed_0" / "events.csv").read_bytes()
    (out / ".aggregate.csv.x1y2.tmp").write_text("left by a killed batch")
    assert main([*args, "--seeds", "0:3"]) == 0  # not --resume: every run again
    runs = pd.read_csv(out / "runs.csv", keep_default_na=False)
    assert list(runs.seed) == [0, 1, 2] and set(runs.status) == {"ok"}
    assert (out / "runs" / "case1" / "sumo" / "seed_0" / "events.csv").read_bytes() == first
    assert pd.read_csv(out / "aggregate.csv").runs[0] == 3
    assert not list(out.rglob("*.tmp"))
    runs_dir = out / "runs" / "case1" / "sumo"
    assert sorted(p.name for p in runs_dir.iterdir()) == ["seed_0", "seed_1", "seed_2"]


@pytest.mark.sumo
@pytest.mark.slow
def test_dask_run_past_its_time_limit(tmp_path, monkeypatch) -> None:
    pytest.importorskip("distributed")
    out = tmp_path / "out"
    # one run, which hangs (a second, normal run could itself exceed so short a limit on a
    # loaded machine: the worker imports the runner and libsumo inside the limit); alone, it
    # is the only thing that can reach the limit, so 1 s does (the limit is the test's cost)
    monkeypatch.setenv("AFEP_SUMO_BATCH_HOOK", "1:hang")
    assert main(["batch", str(_scenario(tmp_path, 1.0)), "--seeds", "1:2", "--controller",
                 "sumo", "--jobs", "1", "--executor", "dask", "--timeout", "1", "--out",
                 str(out), "--quiet"]) == 1
    runs = pd.read_csv(out / "runs.csv", keep_default_na=False)
    assert list(runs.status) == ["timeout"]
    assert "time limit of 1 s" in runs.error[0]
    runs_dir = out / "runs" / "case1" / "sumo"
    assert not runs_dir.exists() or list(runs_dir.iterdir()) == []  # no marker, no staging


def test_unreachable_dask_scheduler_is_bad_input(tmp_path, capsys) -> None:
    pytest.importorskip("distributed")
    import dask

    out = tmp_path / "out"
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        code = main(["batch", str(_scenario(tmp_path)), "--seeds", "0:2", "--executor", "dask",
                     "--scheduler", "tcp://127.0.0.1:9", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("afep-sumo: --scheduler: tcp://127.0.0.1:9: cannot connect")
    assert not out.exists()
