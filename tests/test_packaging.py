"""Packaging: the wheel carries every subpackage and the networks (package data).

A non-editable install (``pip install .``) finds the networks in ``afep_sumo/nets/``; the
source tree and an editable install find them in ``sumo_nets/``.
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed() -> None:
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])
    found = {".".join(p.parent.relative_to(REPO).parts)
             for p in (REPO / "afep_sumo").rglob("__init__.py")}
    assert found <= listed, f"add to pyproject.toml [tool.setuptools] packages: {found - listed}"


def test_nets_found_in_the_source_tree() -> None:
    from afep_sumo.sim.nets import NETS_DIR

    assert (NETS_DIR / "ring.net.xml").is_file() and (NETS_DIR / "ring_wide.net.xml").is_file()


@pytest.mark.slow
def test_wheel_carries_the_networks(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                           "-q", "-w", str(tmp_path), str(REPO)],
                          capture_output=True, text=True, cwd=tmp_path)
    if proc.returncode != 0:
        pytest.skip(f"cannot build a wheel here: {proc.stderr.strip()[-200:]}")
    wheel = next(tmp_path.glob("afep_sumo-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for net in sorted((REPO / "sumo_nets").glob("*.net.xml")):
        assert f"afep_sumo/nets/{net.name}" in names
    assert "afep_sumo/sim/sumo.py" in names and "afep_sumo/core/planner.py" in names
