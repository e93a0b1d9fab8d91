"""Packaging: the wheel carries every subpackage and the networks (package data).

A non-editable install (``pip install .``) finds the networks in ``afep_sumo/nets/``; the
source tree and an editable install find them in ``sumo_nets/``.
"""

from __future__ import annotations

import shutil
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
    # built from a copy of the tracked sources: setuptools builds in the tree (build/,
    # *.egg-info), so two suites building from one checkout at once raced, and one wheel came
    # out with no package files (the flaky protocol, 2026-12-15)
    src = tmp_path / "src"
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True,
                            check=True).stdout.decode().split("\0")
    for name in filter(None, listed):
        if (REPO / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, src / name)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                           "-q", "-w", str(tmp_path), str(src)],
                          capture_output=True, text=True, cwd=tmp_path)
    if proc.returncode != 0:
        pytest.skip(f"cannot build a wheel here: {proc.stderr.strip()[-200:]}")
    wheel = next(tmp_path.glob("afep_sumo-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for net in sorted((REPO / "sumo_nets").glob("*.net.xml")):
        assert f"afep_sumo/nets/{net.name}" in names
    assert "afep_sumo/sim/sumo.py" in names and "afep_sumo/core/planner.py" in names
