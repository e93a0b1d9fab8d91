"""The --gui path (sumo-gui through traci) on a virtual display, when one can be had.

Skipped where ``xvfb-run`` is not installed (it is not a dependency of the product)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from afep_sumo.app.cli import main

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "case1.toml"

pytestmark = pytest.mark.sumo


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="xvfb-run is not installed")
def test_gui_run_gives_the_libsumo_trace(tmp_path: Path) -> None:
    args = ["run", str(CASE1), "--quiet", "--set", "simulation.duration_s=2"]
    cli = [sys.executable, "-m", "afep_sumo.app.cli"]  # this interpreter's package
    done = subprocess.run(["xvfb-run", "-a", *cli, *args, "--gui", "--out",
                           str(tmp_path / "gui")], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert main([*args, "--out", str(tmp_path / "lib")]) == 0
    assert (tmp_path / "gui" / "trace.csv").read_bytes() == \
        (tmp_path / "lib" / "trace.csv").read_bytes()
