"""SUMO's own files of a run: the configurations that ran it and that replay it without Python.

A run's ``sumo/`` directory holds, all with paths relative to it (so it can be moved, and no
file names the staging directory the run was assembled in):

- the network (a copy: ``ring.net.xml``, or ``.net.xml.gz`` when outputs are compressed),
- ``vtypes.add.xml``: the vehicle types, one per vehicle (``<type>@<id>``) carrying what the
  controller would otherwise set through TraCI: the desired speed as ``maxSpeed`` (in SUMO's
  centreline units) and, for HDVs that keep their lane, a lane-change model that never changes
  lanes (``lcStrategic=-1``, ``lcCooperative=-1``, ``lcSpeedGain=0``, ``lcKeepRight=0``,
  ``lcSublane=0``),
- ``routes.rou.xml``: the ring routes and the HDVs' start states,
- ``ego.rou.xml``: the ego's start (only the live run loads it),
- ``live.sumocfg``: what the run started SUMO with (through libsumo, or traci for ``--gui``),
- ``run.sumocfg``: the replay. SUMO drives the HDVs again from the same inputs and seed, and the
  ego (controlled, or driven by SUMO's own model with TraCI re-setting its maximum speed)
  follows its recorded trajectory through SUMO's fcd-replay device
  (``ego.replay.xml``, SUMO's fcd format). ``sumo -c sumo/run.sumocfg`` (or ``sumo-gui``)
  reproduces every trajectory; its outputs are written as ``replay.*.xml`` beside.

No paper equation is implemented here.
"""

from __future__ import annotations

import gzip
import shutil
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

LIVE_CFG = "live.sumocfg"
REPLAY_CFG = "run.sumocfg"
VTYPES = "vtypes.add.xml"
ROUTES = "routes.rou.xml"
EGO_ROUTES = "ego.rou.xml"
#: vType attributes of an HDV that keeps its lane (what laneChangeMode 0 does through TraCI).
KEEP_LANE_ATTRS = {"lcStrategic": "-1", "lcCooperative": "-1", "lcSpeedGain": "0",
                   "lcKeepRight": "0", "lcSublane": "0"}


def output_name(name: str, compress: bool) -> str:
    """``fcd.xml`` or ``fcd.xml.gz`` (SUMO compresses an output whose name ends in .gz)."""
    return f"{name}.gz" if compress else name


def copy_net(net: Path, sumo_dir: Path, compress: bool) -> str:
    """Copy the network into the run; its file name (relative to ``sumo_dir``)."""
    name = Path(net).name
    if compress:
        name += ".gz"
        with open(net, "rb") as src, gzip.GzipFile(sumo_dir / name, "wb", mtime=0) as dst:
            shutil.copyfileobj(src, dst)
    else:
        shutil.copyfile(net, sumo_dir / name)
    return name


def sumocfg(options: Sequence[tuple[str, str]], comment: str = "") -> str:
    """A SUMO configuration file of ``(option, value)`` pairs (option names without ``--``)."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>']
    if comment:
        lines.append(f"<!-- {comment} -->")
    lines.append("<configuration>")
    for key, value in options:
        lines.append(f"    <{key} value={quoteattr(value)}/>")
    lines.append("</configuration>")
    return "\n".join(lines) + "\n"


def extract_vehicle_fcd(fcd: Path, vehicle: str, out: Path, *, vtype: str | None = None) -> None:
    """Write the timesteps of one vehicle of an fcd file (plain or .gz) as a new fcd file
    (``out`` gzipped when its name ends in .gz); ``vtype`` replaces its type attribute."""
    opener = gzip.open if str(fcd).endswith(".gz") else open
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<fcd-export>"]
    with opener(fcd, "rb") as fh:
        time = None
        for event, elem in ET.iterparse(fh, events=("start", "end")):
            if event == "start" and elem.tag == "timestep":
                time = elem.get("time")
            elif event == "end" and elem.tag == "vehicle":
                if elem.get("id") == vehicle:
                    if vtype is not None:
                        elem.set("type", vtype)
                    attrs = " ".join(f"{k}={quoteattr(v)}" for k, v in elem.attrib.items())
                    lines.append(f'    <timestep time="{time}"><vehicle {attrs}/></timestep>')
                elem.clear()
            elif event == "end" and elem.tag == "timestep":
                elem.clear()
    lines.append("</fcd-export>")
    data = ("\n".join(lines) + "\n").encode()
    if str(out).endswith(".gz"):
        with gzip.GzipFile(out, "wb", mtime=0) as dst:
            dst.write(data)
    else:
        Path(out).write_bytes(data)


def read_fcd_positions(fcd: Path) -> dict[tuple[str, str], tuple[float, float]]:
    """``{(time label, vehicle id): (x, y)}`` of an fcd file (plain or .gz); x, y [m] are
    SUMO's front-bumper positions."""
    opener = gzip.open if str(fcd).endswith(".gz") else open
    out: dict[tuple[str, str], tuple[float, float]] = {}
    with opener(fcd, "rb") as fh:
        time = ""
        for event, elem in ET.iterparse(fh, events=("start", "end")):
            if event == "start" and elem.tag == "timestep":
                time = elem.get("time", "")
            elif event == "end" and elem.tag == "vehicle":
                out[(time, elem.get("id", ""))] = (float(elem.get("x", "nan")),
                                                   float(elem.get("y", "nan")))
                elem.clear()
    return out


def max_deviation(a: Path, b: Path) -> dict[str, float]:
    """Largest distance [m] per vehicle between two fcd files, over the (time, vehicle) pairs
    both have; a vehicle missing from ``b`` at a time ``a`` has counts as infinite."""
    pa, pb = read_fcd_positions(a), read_fcd_positions(b)
    out: dict[str, float] = {}
    for key, (x, y) in pa.items():
        other = pb.get(key)
        d = float("inf") if other is None else float(((x - other[0]) ** 2 +
                                                     (y - other[1]) ** 2) ** 0.5)
        out[key[1]] = max(out.get(key[1], 0.0), d)
    return out
