"""The paper's curved road as SUMO networks, generated from Python through netconvert.

The road of the paper's Cases 1 and 2 is a closed circular two-lane road: road edges at radius
64 m (inner) and 70 m (outer), lanes of 3 m, lane centres at 65.5 m and 68.5 m, centred at the
origin. Traffic drives counter-clockwise (right-hand traffic on a left curve), so SUMO lane
index 0 is the outer lane (paper lane 1) and index 1 the inner lane (paper lane 2). Polar angle 0
(the +x axis) is the ray from the centre to Exit 2; the first ring edge starts there. Case 3's
"wider curvy road" keeps the inner edge at 64 m with two 4 m lanes (see ``docs/network.md``).

How the ring stays on the circle through the exit junctions
-----------------------------------------------------------
netconvert cuts edges back from a junction until they stop overlapping. An off-ramp leaving the
outer lane overlaps the ring for metres, so the default junction at a branching node grew to
about 8 m and its internal lanes (Bezier curves) left the circle by 4-9 cm. Every ring node
is therefore given a custom junction shape: the radial segment across the road at the node's
angle. The ring lanes are then cut exactly at the node's angle, the through internal lanes are
0.1 m stubs on the circle, and the ramp starts tangentially at the outer lane's centre (its
edge line is the ring's centreline, lanes spread to the right) and curves away outward on a
circular arc. Ring edges have priority 3, ramps priority 1: every link is major ("M"), there are
no traffic lights and no speed drop on the ring's through lanes.

The speed limit of 13.89 m/s (50 km/h) gives 13.89**2 / 68.5 = 2.82 m/s**2 (0.29 g) lateral
acceleration on the outer lane of the paper's ring. SUMO applies no curve speed limit itself.

Output is byte-reproducible: the plain XML inputs are written with fixed float formatting, and
netconvert's leading "generated on <date>" comment with its configuration (which names the
temporary input files) is replaced by a fixed comment.

No equation of the paper is implemented here; this module only builds the road of its
experiments (Section "Experiments", Fig. 3 and Fig. 5).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from afep_sumo.atomic import write_text_atomic

__all__ = [
    "RING",
    "RING_WIDE",
    "NetconvertError",
    "NetconvertWarning",
    "RingSpec",
    "SumoBinaryNotFoundError",
    "build_all",
    "build_network",
    "find_sumo_binary",
    "main",
    "plain_xml",
]

_RING_PRIORITY = 3
_EXIT_PRIORITY = 1
_NETCONVERT_PRECISION = 6  # digits after the point in the net file [m]
# netconvert offsets each lane from the edge line perpendicular to the last segment. With a
# 0.5 deg chord there, a lane 1.5 m off the centreline ends 1.5 m * sin(0.25 deg) = 6.5 mm beyond
# the radial cut, and the inner lane's 0.1 m junction stub ran 1.6 cm backwards (measured). An
# extra point _END_PAD_M inside each end makes the end segments nearly tangent (1.5 m *
# sin(0.064 deg) = 1.7 mm); netconvert drops shape points closer than 0.1 m, so it is 0.15 m.
_END_PAD_M = 0.15
_HEADER_RE = re.compile(r"<!-- generated on .*?-->\n\n?", re.DOTALL)
_VERSION_RE = re.compile(r"by Eclipse SUMO netconvert (?:Version )?(\S+)")


class SumoBinaryNotFoundError(FileNotFoundError):
    """A SUMO binary (netconvert, sumo) was not found on PATH, beside Python or in SUMO_HOME."""


class NetconvertError(RuntimeError):
    """netconvert failed or wrote a file that is not reproducible.

    Attributes
    ----------
    stderr : str
        netconvert's standard error (empty when the failure was found after the run).
    """

    def __init__(self, message: str, stderr: str = "") -> None:
        super().__init__(f"{message}\n{stderr}".rstrip())
        self.stderr = stderr


class NetconvertWarning(UserWarning):
    """netconvert succeeded but printed warnings (the text is the warning)."""


@dataclass(frozen=True)
class RingSpec:
    """Geometry of a closed circular road with off-ramps.

    Parameters
    ----------
    name : str
        Network name; the file is ``<name>.net.xml``.
    inner_radius_m : float
        Radius of the inner road edge [m].
    lane_width_m : float
        Width of every lane, ramps included [m].
    n_lanes : int
        Number of ring lanes (SUMO index 0 is the outer lane).
    n_arcs : int
        Number of ring edges, equal arcs starting at polar angle 0 (netconvert needs >= 2).
    points_per_degree : int
        Shape points per degree of arc on the ring edges [1/deg].
    speed_limit_mps : float
        Speed limit on the ring edges [m/s].
    exits : tuple of (name, edge_id, angle_deg)
        Off-ramps leaving the outer lane outward at the ring node at ``angle_deg`` [deg],
        which must be a multiple of ``360 / n_arcs``.
    exit_length_m : float
        Length of each ramp [m]; it ends at a dead-end node.
    exit_turn_radius_m : float
        Radius of the ramp's edge line [m]: the ramp starts tangent to the ring and turns
        right (outward) on this arc.
    exit_speed_mps : float
        Speed limit on the ramps [m/s].
    """

    name: str
    inner_radius_m: float
    lane_width_m: float
    n_lanes: int
    n_arcs: int
    points_per_degree: int
    speed_limit_mps: float
    exits: tuple[tuple[str, str, float], ...]
    exit_length_m: float = 50.0
    exit_turn_radius_m: float = 40.0
    exit_speed_mps: float = 11.11

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z0-9_\-]+", self.name):
            raise ValueError(f"name must be a plain file stem, got {self.name!r}")
        for field in ("inner_radius_m", "lane_width_m", "speed_limit_mps", "exit_length_m",
                      "exit_speed_mps"):
            value = getattr(self, field)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{field} must be a positive finite number, got {value!r}")
        if self.n_lanes < 1:
            raise ValueError(f"n_lanes must be >= 1, got {self.n_lanes!r}")
        if self.n_arcs < 2:
            raise ValueError(f"n_arcs must be >= 2 (netconvert refuses a self-loop), "
                             f"got {self.n_arcs!r}")
        if self.points_per_degree < 1:
            raise ValueError(f"points_per_degree must be >= 1, got {self.points_per_degree!r}")
        if not (math.isfinite(self.exit_turn_radius_m)
                and self.exit_turn_radius_m > self.lane_width_m):
            raise ValueError(f"exit_turn_radius_m must exceed lane_width_m, "
                             f"got {self.exit_turn_radius_m!r}")
        if self.exit_length_m >= math.pi * self.exit_turn_radius_m:
            raise ValueError(f"exit_length_m must be shorter than half a turn of "
                             f"exit_turn_radius_m, got {self.exit_length_m!r}")
        ring_ids = set(self.ring_edge_ids) | set(self.node_ids)
        seen: set[str] = set()
        for entry in self.exits:
            if len(entry) != 3:
                raise ValueError(f"exits entries must be (name, edge_id, angle_deg), got {entry!r}")
            name, edge_id, angle = entry
            if edge_id in ring_ids or edge_id in seen or not re.fullmatch(r"[A-Za-z0-9_]+",
                                                                            edge_id):
                raise ValueError(f"exits edge_id {edge_id!r} is not a fresh plain id")
            seen.add(edge_id)
            if not name or '"' in name or "<" in name or "&" in name:
                raise ValueError(f"exits name {name!r} must be non-empty plain text")
            k = angle / self.arc_deg
            if not math.isclose(k, round(k), abs_tol=1e-9):
                raise ValueError(f"exits angle_deg {angle!r} must be a multiple of "
                                 f"{self.arc_deg!r} (a ring node)")
        node_of_exit = [self.node_index(a) for _, _, a in self.exits]
        if len(set(node_of_exit)) != len(node_of_exit):
            raise ValueError("exits must leave at distinct ring nodes")

    @property
    def outer_radius_m(self) -> float:
        """Radius of the outer road edge [m]."""
        return self.inner_radius_m + self.n_lanes * self.lane_width_m

    @property
    def centreline_radius_m(self) -> float:
        """Radius of the edges' centreline (``spreadType="center"``) [m]."""
        return self.inner_radius_m + 0.5 * self.n_lanes * self.lane_width_m

    @property
    def lane_centre_radii_m(self) -> tuple[float, ...]:
        """Radius of each lane centre by SUMO lane index (0 = outer) [m]."""
        return tuple(self.outer_radius_m - (k + 0.5) * self.lane_width_m
                     for k in range(self.n_lanes))

    @property
    def arc_deg(self) -> float:
        """Angular span of one ring edge [deg]."""
        return 360.0 / self.n_arcs

    @property
    def ring_edge_ids(self) -> tuple[str, ...]:
        """Ring edge ids in driving order from angle 0: ``ring0``, ``ring1``, ..."""
        return tuple(f"ring{k}" for k in range(self.n_arcs))

    @property
    def node_ids(self) -> tuple[str, ...]:
        """Ring node ids; node ``n<k>`` is at angle ``k * arc_deg``."""
        return tuple(f"n{k}" for k in range(self.n_arcs))

    def node_index(self, angle_deg: float) -> int:
        """Index of the ring node at ``angle_deg`` [deg] (a multiple of ``arc_deg``)."""
        return round(angle_deg / self.arc_deg) % self.n_arcs


RING = RingSpec(
    name="ring",
    inner_radius_m=64.0,
    lane_width_m=3.0,
    n_lanes=2,
    n_arcs=4,
    points_per_degree=2,
    speed_limit_mps=13.89,
    exits=(("Exit 2", "exit2", 0.0), ("Exit 1", "exit1", 180.0)),
)
"""The paper's road (Cases 1 and 2): lane centres at 68.5 m (index 0) and 65.5 m."""

RING_WIDE = replace(RING, name="ring_wide", lane_width_m=4.0)
"""Case 3's wider curvy road: two 4 m lanes, lane centres at 70 m (index 0) and 66 m."""


def _fmt_point(x: float, y: float) -> str:
    # Fixed format; "+ 0.0" turns -0.0 into 0.0 so the text does not depend on rounding sign.
    return f"{round(x, 6) + 0.0:.6f},{round(y, 6) + 0.0:.6f}"


def _fmt_shape(points: np.ndarray) -> str:
    return " ".join(_fmt_point(float(x), float(y)) for x, y in points)


def _polar(radius: float, angle_deg: float) -> np.ndarray:
    a = math.radians(angle_deg)
    return np.array([radius * math.cos(a), radius * math.sin(a)])


def arc_points(radius_m: float, start_deg: float, end_deg: float,
               points_per_degree: int, end_pad_deg: float = 0.0) -> np.ndarray:
    """Points of a counter-clockwise circular arc about the origin, both ends included.

    Parameters
    ----------
    radius_m : float
        Arc radius [m].
    start_deg, end_deg : float
        Polar angles of the ends [deg], ``end_deg > start_deg``.
    points_per_degree : int
        Sampling density [1/deg].
    end_pad_deg : float
        If positive, an extra point this far inside each end [deg], so that the first and last
        segments are tangent to the circle at the ends (see ``_END_PAD_M``).

    Returns
    -------
    ndarray of shape (n, 2)
        ``round((end_deg - start_deg) * points_per_degree) + 1`` points [m], plus two with
        ``end_pad_deg``.
    """
    n = max(1, round((end_deg - start_deg) * points_per_degree))
    a = np.linspace(start_deg, end_deg, n + 1)
    if end_pad_deg > 0.0:
        a = np.concatenate([a[:1], [start_deg + end_pad_deg], a[1:-1], [end_deg - end_pad_deg],
                            a[-1:]])
    a = np.radians(a)
    return np.column_stack([radius_m * np.cos(a), radius_m * np.sin(a)])


def _exit_shape(spec: RingSpec, angle_deg: float) -> np.ndarray:
    """Edge line of a ramp: starts at the ring node, tangent to the ring, turns right."""
    phi = math.radians(angle_deg)
    start = _polar(spec.centreline_radius_m, angle_deg)
    tangent = np.array([-math.sin(phi), math.cos(phi)])  # counter-clockwise driving direction
    outward = np.array([math.cos(phi), math.sin(phi)])  # to the right of the driving direction
    centre = start + spec.exit_turn_radius_m * outward  # centre of the right-turning arc
    sweep = spec.exit_length_m / spec.exit_turn_radius_m  # [rad]
    n = max(2, math.ceil(math.degrees(sweep)))  # a point per degree of turn
    t = np.linspace(0.0, sweep, n + 1)
    # Position on a clockwise circle about ``centre`` starting at ``start`` heading ``tangent``.
    return (centre[None, :]
            - spec.exit_turn_radius_m * np.cos(t)[:, None] * outward[None, :]
            + spec.exit_turn_radius_m * np.sin(t)[:, None] * tangent[None, :])


def plain_xml(spec: RingSpec) -> tuple[str, str, str]:
    """The plain-XML nodes, edges and connections netconvert builds the network from.

    Parameters
    ----------
    spec : RingSpec
        The road.

    Returns
    -------
    (nodes, edges, connections) : tuple of str
        Contents of the ``.nod.xml``, ``.edg.xml`` and ``.con.xml`` files.
    """
    rc = spec.centreline_radius_m
    nodes = ["<nodes>"]
    for k, node in enumerate(spec.node_ids):
        angle = k * spec.arc_deg
        x, y = _polar(rc, angle)
        # Custom junction shape: the radial segment across the road, so that netconvert cuts
        # every ring lane exactly at the node's angle and the junction has no length.
        shape = np.vstack([_polar(spec.inner_radius_m, angle), _polar(spec.outer_radius_m, angle)])
        nx, ny = _fmt_point(x, y).split(",")
        nodes.append(f'    <node id="{node}" x="{nx}" y="{ny}" type="priority" '
                     f'shape="{_fmt_shape(shape)}"/>')
    edges = ["<edges>"]
    for k, edge in enumerate(spec.ring_edge_ids):
        shape = arc_points(rc, k * spec.arc_deg, (k + 1) * spec.arc_deg, spec.points_per_degree,
                           math.degrees(_END_PAD_M / rc))
        edges.append(
            f'    <edge id="{edge}" from="{spec.node_ids[k]}" '
            f'to="{spec.node_ids[(k + 1) % spec.n_arcs]}" priority="{_RING_PRIORITY}" '
            f'numLanes="{spec.n_lanes}" speed="{spec.speed_limit_mps:.4f}" '
            f'width="{spec.lane_width_m:.4f}" spreadType="center" shape="{_fmt_shape(shape)}"/>')
    connections = ["<connections>"]
    for k, edge in enumerate(spec.ring_edge_ids):
        previous = spec.ring_edge_ids[(k - 1) % spec.n_arcs]
        for lane in range(spec.n_lanes):
            connections.append(f'    <connection from="{previous}" to="{edge}" '
                               f'fromLane="{lane}" toLane="{lane}"/>')
    for name, edge_id, angle in spec.exits:
        k = spec.node_index(angle)
        shape = _exit_shape(spec, k * spec.arc_deg)
        end = f"{edge_id}_end"
        ex, ey = _fmt_point(*shape[-1]).split(",")
        nodes.append(f'    <node id="{end}" x="{ex}" y="{ey}" type="dead_end"/>')
        # spreadType "right" (the default): the lane lies right of the edge line, so the ramp's
        # lane centre starts on the outer ring lane's centre.
        edges.append(
            f'    <edge id="{edge_id}" name="{name}" from="{spec.node_ids[k]}" to="{end}" '
            f'priority="{_EXIT_PRIORITY}" numLanes="1" speed="{spec.exit_speed_mps:.4f}" '
            f'width="{spec.lane_width_m:.4f}" shape="{_fmt_shape(shape)}"/>')
        previous = spec.ring_edge_ids[(k - 1) % spec.n_arcs]
        connections.append(f'    <connection from="{previous}" to="{edge_id}" '
                           f'fromLane="0" toLane="0"/>')
    nodes.append("</nodes>")
    edges.append("</edges>")
    connections.append("</connections>")
    return ("\n".join(nodes) + "\n", "\n".join(edges) + "\n", "\n".join(connections) + "\n")


def find_sumo_binary(name: str) -> str:
    """Path of a SUMO binary: on PATH, else beside ``sys.executable``, else in ``sumo.SUMO_HOME``.

    Parameters
    ----------
    name : str
        Binary name, e.g. ``"netconvert"`` or ``"sumo"``.

    Raises
    ------
    SumoBinaryNotFoundError
        If none of these places has it.
    """
    found = shutil.which(name)
    if found:
        return found
    candidates = [Path(sys.executable).parent / name]
    try:
        import sumo  # the eclipse-sumo wheel

        candidates.append(Path(sumo.SUMO_HOME) / "bin" / name)
    except (ImportError, AttributeError):
        pass
    for candidate in candidates:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    raise SumoBinaryNotFoundError(
        f"SUMO binary {name!r} not found on PATH, beside {sys.executable} or in the eclipse-sumo "
        f"wheel; install it with: pip install eclipse-sumo")


def _reproducible(text: str, spec: RingSpec, tmp_dir: str) -> str:
    """Replace netconvert's dated header (with its configuration) by a fixed comment."""
    match = _HEADER_RE.search(text)
    if match is None:
        raise NetconvertError("netconvert output has no '<!-- generated on' header to strip")
    version = _VERSION_RE.search(match.group(0))
    header = (f"<!-- {spec.name}.net.xml: generated by afep_sumo.sim.network from RingSpec "
              f"{spec.name!r} with Eclipse SUMO netconvert "
              f"{version.group(1) if version else 'unknown'}; "
              f"regenerate with: python -m afep_sumo.sim.network -->\n\n")
    text = text[:match.start()] + header + text[match.end():]
    for volatile in (tmp_dir, os.path.realpath(tmp_dir), Path(tmp_dir).name):
        if volatile in text:
            raise NetconvertError(f"netconvert output still contains the path {volatile!r}")
    return text


def build_network(spec: RingSpec, out_dir: str | os.PathLike[str]) -> Path:
    """Build ``<out_dir>/<spec.name>.net.xml`` with netconvert.

    Parameters
    ----------
    spec : RingSpec
        The road.
    out_dir : path-like
        Output directory, created if missing.

    Returns
    -------
    Path
        The network file (written atomically: temporary file, then rename).

    Raises
    ------
    NetconvertError
        If netconvert exits with an error (its stderr is attached) or its output is not
        reproducible.
    SumoBinaryNotFoundError
        If netconvert is not installed.
    """
    netconvert = find_sumo_binary("netconvert")
    out_path = Path(out_dir) / f"{spec.name}.net.xml"
    out_path.parent.mkdir(parents=True, exist_ok=True)
    nodes, edges, connections = plain_xml(spec)
    with tempfile.TemporaryDirectory(prefix="afep_net_") as tmp:
        for file_name, content in (("ring.nod.xml", nodes), ("ring.edg.xml", edges),
                                   ("ring.con.xml", connections)):
            Path(tmp, file_name).write_text(content, encoding="utf-8")
        cmd = [netconvert,
               "--node-files", "ring.nod.xml",
               "--edge-files", "ring.edg.xml",
               "--connection-files", "ring.con.xml",
               "--output-file", "out.net.xml",
               "--offset.disable-normalization", "true",
               "--no-turnarounds", "true",
               "--output.street-names", "true",
               "--precision", str(_NETCONVERT_PRECISION)]
        # Relative file names and cwd=tmp: no absolute temporary path reaches the output.
        proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise NetconvertError(
                f"netconvert failed (exit code {proc.returncode}) building {spec.name!r}",
                proc.stderr)
        if proc.stderr.strip():
            warnings.warn(f"netconvert building {spec.name!r}: {proc.stderr.strip()}",
                          NetconvertWarning, stacklevel=2)
        text = Path(tmp, "out.net.xml").read_text(encoding="utf-8")
        text = _reproducible(text, spec, tmp)
    write_text_atomic(out_path, text)
    return out_path


def build_all(out_dir: str | os.PathLike[str] = "sumo_nets") -> list[Path]:
    """Build every network of the project (``RING``, ``RING_WIDE``) into ``out_dir``."""
    return [build_network(spec, out_dir) for spec in (RING, RING_WIDE)]


def main(argv: list[str] | None = None) -> int:
    """``python -m afep_sumo.sim.network [--out DIR]``: build all networks; the exit code."""
    parser = argparse.ArgumentParser(prog="python -m afep_sumo.sim.network",
                                     description="Build the project's SUMO networks.")
    parser.add_argument("--out", default="sumo_nets", help="output directory (default sumo_nets)")
    args = parser.parse_args(argv)
    try:
        paths = build_all(args.out)
    except (NetconvertError, SumoBinaryNotFoundError, OSError) as exc:
        print(f"afep-sumo build-net: {exc}", file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
