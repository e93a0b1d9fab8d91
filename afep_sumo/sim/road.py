"""Road geometry of a built ring network, read with sumolib into plain numpy arrays.

The planner's road frame (eqs. 4-8: reference path P_ref, global <-> Frenet transforms) needs the
reference polyline and the lane offsets; the simulator side needs to map SUMO's
``(edge, lane, pos)`` to the paper's polar angle and back. This module computes both from the
lane shapes of the net file (not from SUMO's lane positions, which are in centreline units).

Conventions
-----------
- Ring edges are listed in driving order, starting with the edge that starts at polar angle 0.
- A *closed* polyline has its first point repeated as its last point, so that its segment
  lengths sum to the loop length; consecutive duplicate points are dropped.
- The reference polyline is the centre of lane 0 (SUMO index 0 = the outer lane = paper lane 1),
  starting at polar angle 0 and running counter-clockwise (the driving direction).
- Lane offsets d are positive to the left of the driving direction (towards the centre on this
  left curve): lane 0 -> 0.0, lane 1 -> +lane width on the paper's ring.
- Angles are polar angles about the fitted ring centre [deg], counter-clockwise from the ray
  centre -> Exit 2 (the +x axis in the project's networks).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace

import numpy as np
import sumolib

from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.road import Road
from afep_sumo.core.scene import RoadInfo

__all__ = [
    "REFERENCE_SMOOTHING_M",
    "LaneSegment",
    "RingRoad",
    "RoadGeometry",
    "angle_to_edge_pos",
    "edge_offsets",
    "edge_pos_to_angle",
    "load_ring_road",
    "load_road",
    "ring_route",
]

#: The reference path is fitted to SUMO's lane shape with this RMS tolerance [m]: the lane shape
#: is exact to the net file's 1e-6 m, but its junction stubs carry tiny kinks that an
#: interpolating spline turns into curvature spikes of a few per cent.
REFERENCE_SMOOTHING_M = 1e-5

_DUP_TOL_M = 1e-6  # points closer than this are duplicates [m]
_NODE_TOL_DEG = 1e-3  # angles this close before a node map to the next edge (1.2 mm) [deg]


@dataclass(frozen=True, eq=False)
class LaneSegment:
    """One SUMO lane of the ring (normal or internal junction lane) in driving order.

    Attributes
    ----------
    edge_id, lane_id : str
        SUMO ids (internal ids start with ``':'``).
    lane_index : int
        SUMO lane index (0 = outer lane).
    internal : bool
        True for a junction (internal) lane.
    sumo_length_m : float
        The lane's SUMO length: lane positions run from 0 to this [m]. On normal edges it is
        the edge's (centreline) length.
    shape : ndarray of shape (m, 2)
        The lane centre polyline [m].
    angles_deg : ndarray of shape (m,)
        Polar angle of each shape point, unwrapped, increasing, on the same 360-degree cycle as
        the whole lane loop (the loop starts near 0) [deg].
    offsets_m : ndarray of shape (m,)
        Geometric distance along ``shape`` from its first point [m].
    """

    edge_id: str
    lane_id: str
    lane_index: int
    internal: bool
    sumo_length_m: float
    shape: np.ndarray
    angles_deg: np.ndarray
    offsets_m: np.ndarray

    @property
    def shape_length_m(self) -> float:
        """Geometric length of the lane shape [m]."""
        return float(self.offsets_m[-1])


@dataclass(frozen=True, eq=False)
class RoadGeometry:
    """The ring road as plain arrays.

    Attributes
    ----------
    net_path : str
        The net file read.
    ring_edges : tuple of str
        Normal ring edge ids in driving order, the first starting at angle 0.
    lane_polylines : tuple of ndarray of shape (n_k, 2)
        Closed centre polyline of each lane (by SUMO index) around the whole ring, internal
        junction lanes included, starting at angle 0 [m].
    reference : ndarray of shape (n, 2)
        The reference polyline: ``lane_polylines[0]`` (centre of the outer lane) [m].
    reference_length_m : float
        Length of the closed reference polyline [m].
    lane_offsets_m : tuple of float
        Lateral offset d of each lane centre from the reference, positive to the left
        (towards the centre) [m]; measured as mean radius differences.
    lane_radii_m : tuple of float
        Mean radius of each lane centre about ``centre`` [m].
    lane_width_m : float
        Lane width of the ring edges [m].
    n_lanes : int
        Number of ring lanes.
    centre : tuple of float
        Ring centre (x, y) [m], a least-squares circle fit to the reference.
    speed_limit_mps : float
        Lowest speed limit over the ring's normal lanes [m/s].
    exits : tuple of (name, edge_id, angle_deg)
        Off-ramps: the edge's street name, its id and the polar angle of its start [deg].
    segments : tuple of tuple of LaneSegment
        ``segments[k]`` lists the lanes of lane index k around the ring in driving order,
        normal and internal, starting with the first ring edge.
    """

    net_path: str
    ring_edges: tuple[str, ...]
    lane_polylines: tuple[np.ndarray, ...]
    reference: np.ndarray
    reference_length_m: float
    lane_offsets_m: tuple[float, ...]
    lane_radii_m: tuple[float, ...]
    lane_width_m: float
    n_lanes: int
    centre: tuple[float, float]
    speed_limit_mps: float
    exits: tuple[tuple[str, str, float], ...]
    segments: tuple[tuple[LaneSegment, ...], ...]


def _monotone(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Drop points that do not advance counter-clockwise: netconvert's offset of a lane at a
    junction stub can step back by a few millimetres, a kink a spline would amplify."""
    ang = np.unwrap(np.radians(_polar_deg(points, centre)))
    keep = np.concatenate(([True], ang[1:] > np.maximum.accumulate(ang)[:-1]))
    keep &= ang < ang[0] + 2.0 * math.pi  # nor past the start of the loop
    return points[keep]


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a


def _drop_duplicates(points: np.ndarray) -> np.ndarray:
    """Drop consecutive duplicate points of an (n, 2) polyline."""
    if len(points) < 2:
        return points
    step = np.hypot(*np.diff(points, axis=0).T)
    keep = np.concatenate([[True], step > _DUP_TOL_M])
    return points[keep]


def _fit_circle(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares (Kasa) circle through (n, 2) points: centre (2,) and radius [m]."""
    x, y = points[:, 0], points[:, 1]
    a = np.column_stack([2.0 * x, 2.0 * y, np.ones_like(x)])
    b = x * x + y * y
    (cx, cy, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    return np.array([cx, cy]), float(math.sqrt(c + cx * cx + cy * cy))


def _polar_deg(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    rel = points - centre
    return np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))


def _cumulative_length(points: np.ndarray) -> np.ndarray:
    step = np.hypot(*np.diff(points, axis=0).T)
    return np.concatenate([[0.0], np.cumsum(step)])


def _through_lanes(net: sumolib.net.Net, from_lane: sumolib.net.lane.Lane,
                   to_edge_id: str) -> list[sumolib.net.lane.Lane]:
    """The internal lanes a through connection from ``from_lane`` to ``to_edge_id`` runs on."""
    for conn in from_lane.getOutgoing():
        if (conn.getTo().getID() != to_edge_id
                or conn.getToLane().getIndex() != from_lane.getIndex()):
            continue
        chain: list[sumolib.net.lane.Lane] = []
        via = conn.getViaLaneID()
        while via:
            lane = net.getLane(via)
            chain.append(lane)
            nxt = [c.getViaLaneID() for c in lane.getOutgoing() if c.getViaLaneID()]
            via = nxt[0] if nxt else ""
        return chain
    raise ValueError(f"net has no connection from lane {from_lane.getID()!r} to the same lane "
                     f"index of edge {to_edge_id!r}")


def _ring_cycle(net: sumolib.net.Net) -> list[sumolib.net.edge.Edge]:
    """The closed cycle of normal edges with the most lanes (the ring), in driving order."""
    normal = [e for e in net.getEdges(withInternal=False)]
    if not normal:
        raise ValueError("net has no edges")
    n_lanes = max(e.getLaneNumber() for e in normal)
    candidates = {e.getID(): e for e in normal
                  if e.getLaneNumber() == n_lanes and e.getOutgoing()}  # ramps are dead ends
    start = next(iter(sorted(candidates)))
    cycle = [candidates[start]]
    while True:
        succ = [e for e in cycle[-1].getOutgoing() if e.getID() in candidates]
        if len(succ) != 1:
            raise ValueError(f"edge {cycle[-1].getID()!r} has {len(succ)} ring successors; "
                             f"not a simple ring")
        if succ[0].getID() == start:
            return cycle
        if succ[0] in cycle:
            raise ValueError("ring edges do not form one closed cycle")
        cycle.append(succ[0])


def _roll_to_angle_zero(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Rotate a closed (n, 2) loop (first point == last) so it starts at polar angle 0.

    Inserts the point where the chord crosses angle 0 unless a vertex is already there.
    """
    open_pts = points[:-1]
    ang = np.unwrap(np.radians(_polar_deg(open_pts, centre)))
    target = 2.0 * math.pi * math.ceil(ang[0] / (2.0 * math.pi) - 1e-12)
    if abs(target - ang[0]) < 1e-9 or abs(target - 2.0 * math.pi - ang[0]) < 1e-9:
        return points
    ang_closed = np.concatenate([ang, [ang[0] + 2.0 * math.pi]])
    i = int(np.searchsorted(ang_closed, target, side="right")) - 1
    p0, p1 = points[i] - centre, points[i + 1] - centre
    # Where the chord p0 -> p1 crosses the ray at angle 0 (the +x direction from the centre):
    # its y coordinate (relative to the centre) vanishes.
    t = p0[1] / (p0[1] - p1[1])
    p_star = centre + p0 + t * (p1 - p0)
    loop = np.vstack([p_star[None, :], points[i + 1:-1], points[:i + 1], p_star[None, :]])
    return _drop_duplicates(loop)


def load_road(net_path: str | os.PathLike[str]) -> RoadGeometry:
    """Read a ring network into a :class:`RoadGeometry`.

    Parameters
    ----------
    net_path : path-like
        A ``.net.xml`` built by :mod:`afep_sumo.sim.network` (or any closed ring of normal edges
        with equal lane counts, plus optional dead-end ramps).

    Returns
    -------
    RoadGeometry

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If the network is not a simple counter-clockwise ring.
    """
    path = os.fspath(net_path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"net_path {path!r} does not exist")
    net = sumolib.net.readNet(path, withInternal=True)
    cycle, centre = _ordered_cycle(net)
    ring_ids = tuple(e.getID() for e in cycle)
    n_lanes = cycle[0].getLaneNumber()
    loops = [_lane_loop(net, cycle, k, centre) for k in range(n_lanes)]
    segments = tuple(segs for segs, _ in loops)
    polylines = tuple(poly for _, poly in loops)
    radii = tuple(float(np.mean(np.hypot(*(p[:-1] - centre).T))) for p in polylines)
    offsets = tuple(radii[0] - r for r in radii)  # left of CCW travel = towards the centre
    ref = polylines[0]
    speeds = [lane.getSpeed() for e in cycle for lane in e.getLanes()]
    return RoadGeometry(
        net_path=path,
        ring_edges=ring_ids,
        lane_polylines=polylines,
        reference=ref,
        reference_length_m=float(_cumulative_length(ref)[-1]),
        lane_offsets_m=offsets,
        lane_radii_m=radii,
        lane_width_m=float(cycle[0].getLane(0).getWidth()),
        n_lanes=n_lanes,
        centre=(float(centre[0]), float(centre[1])),
        speed_limit_mps=float(min(speeds)),
        exits=_exits(net, cycle, centre),
        segments=segments,
    )


def _ordered_cycle(net: sumolib.net.Net) -> tuple[list[sumolib.net.edge.Edge], np.ndarray]:
    """The ring's edges starting at polar angle 0, and the ring's centre (a circle fitted to
    all normal lane-0 points)."""
    cycle = _ring_cycle(net)
    lane0_pts = np.vstack([np.asarray(e.getLane(0).getShape(), dtype=float)[:, :2]
                           for e in cycle])
    centre, _ = _fit_circle(lane0_pts)
    start_angles = np.array([_polar_deg(np.asarray(e.getLane(0).getShape(), float)[:1, :2],
                                        centre)[0] for e in cycle])
    first = int(np.argmin(np.abs((start_angles + 180.0) % 360.0 - 180.0)))
    return cycle[first:] + cycle[:first], centre


def _lane_loop(net: sumolib.net.Net, cycle: list[sumolib.net.edge.Edge], k: int,
               centre: np.ndarray) -> tuple[tuple[LaneSegment, ...], np.ndarray]:
    """Lane index ``k`` around the ring: its segments (normal and internal lanes, in driving
    order) and its closed centre polyline starting at angle 0."""
    ring_ids = tuple(e.getID() for e in cycle)
    lanes: list[sumolib.net.lane.Lane] = []
    for i, edge in enumerate(cycle):
        lane = edge.getLane(k)
        lanes.append(lane)
        lanes.extend(_through_lanes(net, lane, ring_ids[(i + 1) % len(cycle)]))
    shapes = [np.asarray(lane.getShape(), dtype=float)[:, :2] for lane in lanes]
    loop = _drop_duplicates(np.vstack(shapes))
    if np.hypot(*(loop[-1] - loop[0])) > _DUP_TOL_M:
        loop = np.vstack([loop, loop[:1]])
    else:
        loop[-1] = loop[0]
    # One unwrapped angle cycle for the whole lane, shifted so it starts within +-180 of 0.
    all_ang = np.degrees(np.unwrap(np.radians(_polar_deg(np.vstack(shapes), centre))))
    if all_ang[-1] <= all_ang[0]:
        raise ValueError(f"lane index {k} does not run counter-clockwise about the centre")
    shift = -360.0 * round(all_ang[0] / 360.0)
    all_ang = all_ang + shift
    segs = []
    pos = 0
    for lane, shape in zip(lanes, shapes, strict=True):
        ang = all_ang[pos:pos + len(shape)]
        pos += len(shape)
        segs.append(LaneSegment(
            edge_id=lane.getEdge().getID(), lane_id=lane.getID(), lane_index=k,
            internal=lane.getID().startswith(":"),
            sumo_length_m=float(lane.getLength()), shape=_frozen(shape),
            angles_deg=_frozen(ang), offsets_m=_frozen(_cumulative_length(shape))))
    rolled = _monotone(_roll_to_angle_zero(loop, centre)[:-1], centre)
    return tuple(segs), _frozen(np.vstack([rolled, rolled[:1]]))


def _exits(net: sumolib.net.Net, cycle: list[sumolib.net.edge.Edge],
           centre: np.ndarray) -> tuple[tuple[str, str, float], ...]:
    """The off-ramps: (street name, edge id, polar angle of the start [deg]), by edge id."""
    ring_ids = {e.getID() for e in cycle}
    ring_nodes = {e.getFromNode().getID() for e in cycle}
    exits = []
    for edge in net.getEdges(withInternal=False):
        if edge.getID() in ring_ids or edge.getFromNode().getID() not in ring_nodes:
            continue
        node = np.asarray(edge.getFromNode().getCoord(), dtype=float)[None, :2]
        angle = round(float(_polar_deg(node, centre)[0]), 9) % 360.0
        exits.append((edge.getName() or edge.getID(), edge.getID(), angle))
    exits.sort(key=lambda e: e[1])
    return tuple(exits)


def _reference_s_at_angle(geom: RoadGeometry, angle_deg: float) -> float:
    """Arc length along the reference from its start (angle 0) to its point at ``angle_deg``.

    ``angle_deg`` is unwrapped: a slightly negative angle gives a slightly negative s, an angle
    above 360 an s beyond the loop length (linear extrapolation with the reference radius) [m].
    """
    ref = geom.reference
    ang = np.degrees(np.unwrap(np.radians(_polar_deg(ref, np.asarray(geom.centre)))))
    ang = ang - 360.0 * round(ang[0] / 360.0)
    s = _cumulative_length(ref)
    r0 = geom.lane_radii_m[0]
    if angle_deg < ang[0]:
        return float(math.radians(angle_deg - ang[0]) * r0)
    if angle_deg > ang[-1]:
        return float(s[-1] + math.radians(angle_deg - ang[-1]) * r0)
    return float(np.interp(angle_deg, ang, s))


def edge_offsets(geom: RoadGeometry) -> dict[str, tuple[float, float]]:
    """Start of every ring edge along the reference, and its SUMO length.

    Parameters
    ----------
    geom : RoadGeometry

    Returns
    -------
    dict of str to (start_s_m, sumo_length_m)
        For each normal ring edge and each internal through edge (ids starting with ``':'``):
        the arc length along lane 0's centre from angle 0 to the edge's start [m], and the
        SUMO length of the edge (lane positions run from 0 to it, in centreline units) [m].
        A vehicle at SUMO position ``pos`` on edge ``e`` is at polar angle
        ``edge_pos_to_angle(geom, e, lane, pos)``; on the ring this is, to within the shape
        sampling, ``(start_s + pos / sumo_length * lane0_edge_length) / r0`` in radians.
    """
    out: dict[str, tuple[float, float]] = {}
    for seg in geom.segments[0]:
        start_s = _reference_s_at_angle(geom, float(seg.angles_deg[0]))
        out[seg.edge_id] = (start_s, seg.sumo_length_m)
    return out


def _segment(geom: RoadGeometry, edge_id: str, lane_index: int) -> LaneSegment:
    _check_lane(geom, lane_index)
    for seg in geom.segments[lane_index]:
        if seg.edge_id == edge_id:
            return seg
    raise ValueError(f"edge_id {edge_id!r} is not a ring edge of lane index {lane_index}")


def _check_lane(geom: RoadGeometry, lane_index: int) -> None:
    if not (isinstance(lane_index, (int, np.integer)) and 0 <= lane_index < geom.n_lanes):
        raise ValueError(f"lane_index must be an int in [0, {geom.n_lanes}), got {lane_index!r}")


def angle_to_edge_pos(geom: RoadGeometry, lane_index: int, angle_deg: float) -> tuple[str, float]:
    """SUMO edge and lane position whose lane point is at a polar angle.

    Parameters
    ----------
    geom : RoadGeometry
    lane_index : int
        SUMO lane index (0 = outer lane = paper lane 1).
    angle_deg : float
        Polar angle [deg], any real (taken modulo 360).

    Returns
    -------
    (edge_id, pos_m) : (str, float)
        A normal ring edge and the SUMO position on it [m] (centreline units: the geometric
        distance along the lane's shape times ``sumo_length / shape_length``, which is how SUMO
        places a lane position on the lane's shape). An angle on a node (a zero-length junction)
        maps to position 0 of the downstream edge. An angle strictly inside a junction of
        non-zero length, covered by no normal edge, maps to the internal edge.

    Raises
    ------
    ValueError
        For a bad ``lane_index`` or a non-finite angle.
    """
    _check_lane(geom, lane_index)
    if not math.isfinite(angle_deg):
        raise ValueError(f"angle_deg must be finite, got {angle_deg!r}")
    a = angle_deg % 360.0
    for want_internal in (False, True):
        for seg in geom.segments[lane_index]:
            if seg.internal != want_internal:
                continue
            lo, hi = float(seg.angles_deg[0]), float(seg.angles_deg[-1])
            for cand in (a, a + 360.0, a - 360.0):
                # Half-open, shifted by the tolerance: a point on a node (up to _NODE_TOL_DEG
                # before it) belongs to the downstream edge at position 0.
                if lo - _NODE_TOL_DEG <= cand < hi - _NODE_TOL_DEG:
                    offset = float(np.interp(cand, seg.angles_deg, seg.offsets_m))
                    pos = offset * seg.sumo_length_m / seg.shape_length_m
                    return seg.edge_id, min(max(pos, 0.0), seg.sumo_length_m)
    raise ValueError(f"angle_deg {angle_deg!r} is not covered by lane index {lane_index}")


def edge_pos_to_angle(geom: RoadGeometry, edge_id: str, lane_index: int, pos_m: float) -> float:
    """Polar angle [deg, in [0, 360)] of SUMO position ``pos_m`` on a ring edge's lane.

    The inverse of :func:`angle_to_edge_pos`; ``edge_id`` may be an internal through edge.
    """
    seg = _segment(geom, edge_id, lane_index)
    if not math.isfinite(pos_m):
        raise ValueError(f"pos_m must be finite, got {pos_m!r}")
    offset = min(max(pos_m, 0.0), seg.sumo_length_m) * seg.shape_length_m / seg.sumo_length_m
    return float(np.interp(offset, seg.offsets_m, seg.angles_deg)) % 360.0


def ring_route(geom: RoadGeometry, laps: int, start_edge: str | None = None) -> list[str]:
    """Ring edge ids for ``laps`` laps, starting at ``start_edge`` (default: the first edge).

    Parameters
    ----------
    geom : RoadGeometry
    laps : int
        Number of laps, >= 1.
    start_edge : str, optional
        A ring edge id to start from.

    Returns
    -------
    list of str
        ``laps * len(geom.ring_edges)`` edge ids in driving order.
    """
    if not isinstance(laps, (int, np.integer)) or isinstance(laps, bool) or laps < 1:
        raise ValueError(f"laps must be an int >= 1, got {laps!r}")
    edges = list(geom.ring_edges)
    if start_edge is not None:
        if start_edge not in edges:
            raise ValueError(f"start_edge {start_edge!r} is not a ring edge {edges}")
        i = edges.index(start_edge)
        edges = edges[i:] + edges[:i]
    return edges * int(laps)


# ---------------------------------------------------------------------------------------------
# the ring as a Road


@dataclass(frozen=True)
class RingRoad(Road):
    """The paper's ring as a :class:`~afep_sumo.core.road.Road`: SUMO's geometry (for insertion
    and routes), the reference path fitted to lane 0's shape and the planner's view.

    Load it with :func:`load_ring_road`; the goal is set by :meth:`with_goal` (the road itself
    does not depend on a planner parameter, so a batch caches one per network).
    """

    geometry: RoadGeometry
    reference_path: ReferencePath
    road_info: RoadInfo

    @property
    def path(self) -> ReferencePath:
        return self.reference_path

    @property
    def info(self) -> RoadInfo:
        return self.road_info

    @property
    def lane_radii_m(self) -> tuple[float, ...]:
        """Mean radius of each lane centre about the ring's centre [m] (by SUMO index)."""
        return tuple(float(r) for r in self.geometry.lane_radii_m)

    def with_goal(self, goal_angle_deg: float) -> RingRoad:
        """The goal at polar angle ``goal_angle_deg``: arc length R1 * theta_goal [m]."""
        info = self.road_info
        goal_s = min(info.r1 * math.radians(goal_angle_deg), info.length)
        return replace(self, road_info=replace(info, goal_s=goal_s))


def load_ring_road(net_path: str | os.PathLike[str]) -> RingRoad:
    """The ring of ``net_path`` as a :class:`RingRoad`, its goal at the end of a lap."""
    geometry = load_road(net_path)
    path = ReferencePath(geometry.reference, closed=True, smoothing=REFERENCE_SMOOTHING_M)
    r1 = path.length / (2.0 * math.pi)
    info = RoadInfo(
        length=path.length, closed=True, r1=r1,
        lane_offsets=tuple(float(d) for d in geometry.lane_offsets_m),
        lane_width=float(geometry.lane_width_m),
        goal_s=path.length,
    )
    return RingRoad(geometry=geometry, reference_path=path, road_info=info)
