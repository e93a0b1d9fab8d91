"""The ring networks, built with the real netconvert, read with sumolib and driven with libsumo."""

from __future__ import annotations

import contextlib
import io
import itertools
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import sumolib
from hypothesis import given, settings
from hypothesis import strategies as st
from sumolib.geomhelper import polyLength, positionAtShapeOffset

from afep_sumo.app.cli import main as cli_main
from afep_sumo.sim.network import (
    RING,
    RING_WIDE,
    NetconvertError,
    RingSpec,
    build_network,
    find_sumo_binary,
    main,
    plain_xml,
)
from afep_sumo.sim.road import (
    angle_to_edge_pos,
    edge_offsets,
    edge_pos_to_angle,
    load_road,
    ring_route,
)

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "sumo_nets"
SPECS = {"ring": RING, "ring_wide": RING_WIDE}
TOL_M = 0.05


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The nets as ``afep-sumo build-net --out DIR`` builds them (it prints their paths)."""
    out = tmp_path_factory.mktemp("nets")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert cli_main(["build-net", "--out", str(out)]) == 0
    paths = [Path(line) for line in printed.getvalue().splitlines()]
    assert paths == [out / "ring.net.xml", out / "ring_wide.net.xml"]
    assert sorted(out.iterdir()) == sorted(paths)  # nothing else (no temporary file left)
    return {p.name.removesuffix(".net.xml"): p for p in paths}


# The geometry tests read the committed nets (no netconvert needed): that they are what the
# builder makes today is test_regenerated_nets_are_byte_identical_to_committed's job.
@pytest.fixture(scope="module")
def nets() -> dict[str, sumolib.net.Net]:
    return {name: sumolib.net.readNet(str(COMMITTED / f"{name}.net.xml"), withInternal=True)
            for name in SPECS}


@pytest.fixture(scope="module")
def roads():
    return {name: load_road(COMMITTED / f"{name}.net.xml") for name in SPECS}


def _polar(points) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(points, dtype=float)[:, :2]
    return np.hypot(p[:, 0], p[:, 1]), np.degrees(np.arctan2(p[:, 1], p[:, 0]))


def _ring_lanes(net: sumolib.net.Net, lane_index: int) -> list[sumolib.net.lane.Lane]:
    """Normal ring lanes and the internal lanes of the ring's through connections."""
    lanes = []
    for edge in net.getEdges(withInternal=False):
        if not edge.getID().startswith("ring"):
            continue
        lane = edge.getLane(lane_index)
        lanes.append(lane)
        for conn in lane.getOutgoing():
            if conn.getTo().getID().startswith("ring") and conn.getViaLaneID():
                lanes.append(net.getLane(conn.getViaLaneID()))
    return lanes


# --- the generated files ---------------------------------------------------------------------
@pytest.mark.sumo
@pytest.mark.parametrize("name", sorted(SPECS))
def test_regenerated_nets_are_byte_identical_to_committed(built, name):
    committed = COMMITTED / f"{name}.net.xml"
    assert committed.is_file(), f"{committed} missing: run python -m afep_sumo.sim.network"
    assert built[name].read_bytes() == committed.read_bytes(), (
        f"{committed} is stale: regenerate with python -m afep_sumo.sim.network")


@pytest.mark.sumo
@pytest.mark.parametrize("name", sorted(SPECS))
def test_no_volatile_header_or_paths(built, name):
    text = built[name].read_text(encoding="utf-8")
    assert "generated on" not in text
    assert "/tmp" not in text and "afep_net_" not in text
    assert "netconvertConfiguration" not in text


@pytest.mark.sumo
def test_build_is_deterministic_across_directories(tmp_path):
    a = build_network(RING, tmp_path / "a")
    b = build_network(RING, tmp_path / "b")
    assert a.read_bytes() == b.read_bytes()


def test_plain_xml_geometry():
    nodes, edges, connections = plain_xml(RING)
    assert nodes.count("<node ") == 4 + 2
    assert edges.count('spreadType="center"') == 4
    assert connections.count("<connection ") == 4 * 2 + 2


@pytest.mark.sumo
def test_netconvert_failure_raises_with_stderr(tmp_path, monkeypatch):
    from afep_sumo.sim import network

    bad = ("<nodes>\n</nodes>\n",
           "<edges>\n    <edge id=\"x\" from=\"nope\" to=\"nada\"/>\n</edges>\n",
           "<connections>\n</connections>\n")
    monkeypatch.setattr(network, "plain_xml", lambda spec: bad)
    with pytest.raises(NetconvertError) as info:
        build_network(RING, tmp_path)
    assert info.value.stderr
    assert not (tmp_path / "ring.net.xml").exists()


@pytest.mark.sumo
def test_main_builds_into_out(tmp_path, capsys):
    assert main(["--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ring.net.xml", "ring_wide.net.xml"]
    assert "ring.net.xml" in capsys.readouterr().out


def test_a_netconvert_failure_is_reported_with_exit_1(tmp_path, monkeypatch, capsys):
    from afep_sumo.sim import network

    def failing(out_dir):
        raise NetconvertError("netconvert failed (exit code 1) building 'ring'", "stderr text")

    monkeypatch.setattr(network, "build_all", failing)
    assert cli_main(["build-net", "--out", str(tmp_path)]) == 1
    assert main(["--out", str(tmp_path)]) == 1
    # the message, then netconvert's own diagnostics
    err = capsys.readouterr().err.splitlines()
    assert err == ["afep-sumo: run failed: netconvert failed (exit code 1) building 'ring'",
                   "stderr text",
                   "afep-sumo build-net: netconvert failed (exit code 1) building 'ring'",
                   "stderr text"]
    assert list(tmp_path.iterdir()) == []


def test_a_missing_netconvert_names_the_fix(tmp_path, monkeypatch, capsys):
    from afep_sumo.sim import network

    monkeypatch.setattr(network.shutil, "which", lambda name: None)
    monkeypatch.setattr(network.sys, "executable", str(tmp_path / "python"))
    monkeypatch.setitem(sys.modules, "sumo", None)  # no eclipse-sumo wheel
    with pytest.raises(network.SumoBinaryNotFoundError, match="pip install eclipse-sumo"):
        find_sumo_binary("netconvert")
    assert cli_main(["build-net", "--out", str(tmp_path / "nets")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("afep-sumo: SUMO binary 'netconvert' not found") and "\n" not in err
    assert not (tmp_path / "nets").exists()


@pytest.mark.parametrize("kwargs, field", [
    ({"name": "ring/../x"}, "name"),
    ({"inner_radius_m": math.nan}, "inner_radius_m"),
    ({"speed_limit_mps": 0.0}, "speed_limit_mps"),
    ({"n_lanes": 0}, "n_lanes"),
    ({"exit_turn_radius_m": 3.0}, "exit_turn_radius_m"),
    ({"exit_length_m": 126.0}, "exit_length_m"),  # >= pi x 40 m
    ({"exits": (("Exit 9", "exit9"),)}, "exits entries"),
    ({"exits": (("Exit 8", "exit8", 90.0), ("Exit 9", "exit8", 180.0))}, "edge_id"),
    ({"exits": (("Exit <9>", "exit9", 90.0),)}, "exits name"),
    ({"exits": (("Exit 8", "exit8", 90.0), ("Exit 9", "exit9", 450.0))}, "distinct ring nodes"),
    ({"n_arcs": 1}, "n_arcs"),
    ({"lane_width_m": -3.0}, "lane_width_m"),
    ({"exits": (("Exit 9", "exit9", 45.0),)}, "angle_deg"),
    ({"exits": (("Exit 9", "ring0", 0.0),)}, "edge_id"),
    ({"points_per_degree": 0}, "points_per_degree"),
])
def test_ring_spec_rejects_bad_values(kwargs, field):
    base = {"name": "r", "inner_radius_m": 64.0, "lane_width_m": 3.0, "n_lanes": 2, "n_arcs": 4,
            "points_per_degree": 2, "speed_limit_mps": 13.89, "exits": ()}
    with pytest.raises(ValueError, match=field):
        RingSpec(**{**base, **kwargs})


def test_spec_radii():
    assert RING.lane_centre_radii_m == (68.5, 65.5)
    assert RING.centreline_radius_m == 67.0
    assert RING_WIDE.lane_centre_radii_m == (70.0, 66.0)
    assert (RING_WIDE.inner_radius_m, RING_WIDE.outer_radius_m) == (64.0, 72.0)


# --- geometry read back independently with sumolib -------------------------------------------

@pytest.mark.parametrize("name", sorted(SPECS))
def test_every_ring_lane_point_on_its_circle(nets, name):
    net = nets[name]
    for k, radius in enumerate(SPECS[name].lane_centre_radii_m):
        lanes = _ring_lanes(net, k)
        assert sum(ln.getID().startswith(":") for ln in lanes) == 4  # through every junction
        r = np.concatenate([_polar(ln.getShape())[0] for ln in lanes])
        assert np.max(np.abs(r - radius)) < TOL_M, (name, k, np.max(np.abs(r - radius)))


@pytest.mark.parametrize("name", sorted(SPECS))
def test_lanes_run_counter_clockwise(nets, name):
    for k in range(2):
        for lane in _ring_lanes(nets[name], k):
            _, ang = _polar(lane.getShape())
            step = np.diff(np.unwrap(np.radians(ang)))
            if lane.getID().startswith(":"):
                # junction stubs are 0.1 m long; netconvert's offset of the inner lane leaves
                # them at most a few mm out of step (1e-4 rad = 7 mm at 70 m), never more
                assert np.all(step >= -1e-4), lane.getID()
            else:
                assert np.all(step > 0.0), lane.getID()


@pytest.mark.parametrize("name", sorted(SPECS))
def test_ring_edges_start_at_their_node_angles(nets, name):
    for i in range(4):
        edge = nets[name].getEdge(f"ring{i}")
        assert edge.getFromNode().getID() == f"n{i}"
        for lane in edge.getLanes():
            _, ang = _polar(lane.getShape()[:1])
            assert abs((ang[0] - 90.0 * i + 180.0) % 360.0 - 180.0) < 0.1


@pytest.mark.parametrize("name", sorted(SPECS))
def test_exits_leave_the_outer_lane_outward(nets, name):
    net = nets[name]
    spec = SPECS[name]
    for title, edge_id, angle in spec.exits:
        edge = net.getEdge(edge_id)
        assert edge.getName() == title
        assert edge.getLaneNumber() == 1
        assert edge.getToNode().getType() == "dead_end"
        _, node_ang = _polar([edge.getFromNode().getCoord()])
        assert abs((node_ang[0] - angle + 180.0) % 360.0 - 180.0) < 1e-6
        r, _ = _polar(edge.getLane(0).getShape())
        assert abs(r[0] - spec.lane_centre_radii_m[0]) < TOL_M  # starts on the outer lane
        assert np.all(np.diff(r) > 0.0) and r[-1] - r[0] > 20.0  # and leaves outward
        length = edge.getLane(0).getLength()
        assert 40.0 < length < 60.0
        from_lanes = {(conn.getFrom().getID(), conn.getFromLane().getIndex())
                      for ring in net.getEdges(withInternal=False)
                      if ring.getID().startswith("ring")
                      for lane in ring.getLanes() for conn in lane.getOutgoing()
                      if conn.getTo() is edge}
        upstream = f"ring{(spec.node_index(angle) - 1) % spec.n_arcs}"
        assert from_lanes == {(upstream, 0)}  # from the outer lane only


@pytest.mark.parametrize("name", sorted(SPECS))
def test_ring_has_priority_no_lights_no_speed_drop(nets, name):
    net = nets[name]
    assert net.getTrafficLights() == []
    for k in range(2):
        for lane in _ring_lanes(net, k):
            assert lane.getSpeed() == pytest.approx(13.89)
            for conn in lane.getOutgoing():
                assert conn.getState() == "M"
    for node in net.getNodes():
        assert node.getType() in ("priority", "dead_end")


# --- load_road -------------------------------------------------------------------------------

@pytest.mark.parametrize("name, offsets", [("ring", (0.0, 3.0)), ("ring_wide", (0.0, 4.0))])
def test_load_road(roads, name, offsets):
    g = roads[name]
    spec = SPECS[name]
    assert g.ring_edges == ("ring0", "ring1", "ring2", "ring3")
    assert g.n_lanes == 2 and g.lane_width_m == spec.lane_width_m
    assert np.allclose(g.lane_offsets_m, offsets, atol=TOL_M)
    assert np.allclose(g.centre, (0.0, 0.0), atol=1e-3)
    assert g.speed_limit_mps == pytest.approx(13.89)
    assert g.exits == (("Exit 1", "exit1", 180.0), ("Exit 2", "exit2", 0.0))
    for k, poly in enumerate(g.lane_polylines):
        assert poly.ndim == 2 and poly.shape[1] == 2 and len(poly) > 720
        assert np.array_equal(poly[0], poly[-1])  # closed
        assert np.all(np.hypot(*np.diff(poly, axis=0).T) > 0.0)  # no duplicates
        r, ang = _polar(poly)
        assert np.max(np.abs(r - spec.lane_centre_radii_m[k])) < TOL_M
        assert abs(ang[0]) < 1e-6  # starts at angle 0
        assert np.all(np.diff(np.unwrap(np.radians(ang))) > 0.0)
    assert g.reference is g.lane_polylines[0]
    r0 = spec.lane_centre_radii_m[0]
    assert g.reference_length_m == pytest.approx(2 * math.pi * r0, abs=0.01)
    assert not g.reference.flags.writeable


@pytest.mark.parametrize("name", sorted(SPECS))
def test_edge_offsets(roads, name):
    g = roads[name]
    spec = SPECS[name]
    offs = edge_offsets(g)
    quarter = 0.5 * math.pi * spec.lane_centre_radii_m[0]
    for i, edge in enumerate(g.ring_edges):
        start, length = offs[edge]
        assert start == pytest.approx(i * quarter, abs=0.01)
        assert length == pytest.approx(0.5 * math.pi * spec.centreline_radius_m, abs=0.01)


def test_roll_to_angle_zero_inserts_the_point_at_angle_zero():
    from afep_sumo.sim.road import _roll_to_angle_zero

    a = np.radians(np.arange(37.3, 37.3 + 360.0, 1.0))
    loop = np.column_stack([10.0 * np.cos(a), 10.0 * np.sin(a)])
    loop = np.vstack([loop, loop[:1]])
    rolled = _roll_to_angle_zero(loop, np.zeros(2))
    assert np.array_equal(rolled[0], rolled[-1])
    assert len(rolled) == len(loop) + 1
    _, ang = _polar(rolled)
    assert abs(ang[0]) < 1e-9 and ang[1] == pytest.approx(0.3)
    assert np.all(np.diff(np.unwrap(np.radians(ang))) > 0.0)


def test_load_road_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_road(tmp_path / "nope.net.xml")


def _lane_point(net, edge_id: str, lane_index: int, pos: float) -> np.ndarray:
    lane = net.getEdge(edge_id).getLane(lane_index)
    shape = lane.getShape()
    # SUMO places lane position pos at pos * (shape length / lane length) along the shape.
    return np.asarray(positionAtShapeOffset(shape, pos * polyLength(shape) / lane.getLength()))


@pytest.mark.parametrize("name", sorted(SPECS))
@pytest.mark.parametrize("lane_index", [0, 1])
@pytest.mark.parametrize("angle", [-6.0, 0.0, 2.0, 10.0, 45.0, 89.99, 90.0, 180.0, 271.3, 359.9])
def test_angle_to_edge_pos_lands_on_polar_point(nets, roads, name, lane_index, angle):
    g = roads[name]
    edge, pos = angle_to_edge_pos(g, lane_index, angle)
    assert edge in g.ring_edges
    assert 0.0 <= pos <= nets[name].getEdge(edge).getLength()
    r = SPECS[name].lane_centre_radii_m[lane_index]
    want = r * np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
    got = _lane_point(nets[name], edge, lane_index, pos)
    assert np.hypot(*(got - want)) < TOL_M


@settings(max_examples=100, deadline=None)
@given(angle=st.floats(-720.0, 720.0), lane_index=st.sampled_from([0, 1]))
def test_angle_edge_pos_round_trip(nets, roads, angle, lane_index):
    g = roads["ring"]
    edge, pos = angle_to_edge_pos(g, lane_index, angle)
    back = edge_pos_to_angle(g, edge, lane_index, pos)
    assert abs((back - angle + 180.0) % 360.0 - 180.0) < 2e-3
    r = RING.lane_centre_radii_m[lane_index]
    want = r * np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
    assert np.hypot(*(_lane_point(nets["ring"], edge, lane_index, pos) - want)) < TOL_M


def test_angle_to_edge_pos_rejects_bad_lane(roads):
    with pytest.raises(ValueError, match="lane_index"):
        angle_to_edge_pos(roads["ring"], 2, 0.0)
    with pytest.raises(ValueError, match="angle_deg"):
        angle_to_edge_pos(roads["ring"], 0, float("nan"))


def test_ring_route(roads):
    g = roads["ring"]
    assert ring_route(g, 2) == ["ring0", "ring1", "ring2", "ring3"] * 2
    assert ring_route(g, 1, start_edge="ring2") == ["ring2", "ring3", "ring0", "ring1"]
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="laps"):
            ring_route(g, bad)


# --- real SUMO -------------------------------------------------------------------------------

@pytest.mark.sumo
def test_vehicles_drive_the_ring_through_the_exit_junctions(built, roads):
    import libsumo as traci

    g = roads["ring"]
    step = 0.5
    traci.start([find_sumo_binary("sumo"), "-n", str(built["ring"]), "--no-step-log", "true",
                 "--step-length", str(step), "--seed", "1", "--collision.action", "warn",
                 "--begin", "0"])
    try:
        traci.vehicletype.copy("DEFAULT_VEHTYPE", "steady")
        traci.vehicletype.setImperfection("steady", 0.0)
        traci.vehicletype.setSpeedFactor("steady", 1.0)
        traci.vehicletype.setSpeedDeviation("steady", 0.0)
        traci.route.add("leave", [*ring_route(g, 1, start_edge="ring1")[:-1], "exit2"])
        for vid, lane, angle in (("outer", 0, 2.0), ("inner", 1, 10.0)):
            edge, pos = angle_to_edge_pos(g, lane, angle)
            traci.route.add(f"laps_{vid}", ring_route(g, 8, start_edge=edge))
            traci.vehicle.add(vid, f"laps_{vid}", typeID="steady", departLane=str(lane),
                              departPos=str(pos), departSpeed="max")
            traci.vehicle.setLaneChangeMode(vid, 0)
        traci.vehicle.add("leaver", "leave", typeID="steady", departLane="0", departSpeed="max")
        teleports, collisions, arrived = 0, 0, set()
        roads: dict[str, list[str]] = {"outer": [], "inner": []}
        for i in range(400):  # 200 s: about 6 laps at 13.89 m/s
            traci.simulationStep()
            teleports += traci.simulation.getStartingTeleportNumber()
            collisions += traci.simulation.getCollidingVehiclesNumber()
            arrived.update(traci.simulation.getArrivedIDList())
            for vid, lane in (("outer", 0), ("inner", 1)):
                x, y = traci.vehicle.getPosition(vid)
                # front bumper on the lane centre, through every junction
                assert abs(math.hypot(x, y) - RING.lane_centre_radii_m[lane]) < TOL_M
                assert traci.vehicle.getLaneIndex(vid) == lane
                road = traci.vehicle.getRoadID(vid)
                if not road.startswith(":") and (not roads[vid] or roads[vid][-1] != road):
                    roads[vid].append(road)
                if i * step > 10.0:  # after accelerating: never slowed by a junction
                    assert traci.vehicle.getSpeed(vid) > 13.8
        assert teleports == 0 and collisions == 0
        assert "leaver" in arrived  # the ramp is usable
        for seq in roads.values():
            assert set(seq) == {"ring0", "ring1", "ring2", "ring3"}  # never on a ramp
            passes = list(itertools.pairwise(seq))
            # through both exit junctions (n0: ring3 -> ring0, n2: ring1 -> ring2) every lap
            assert passes.count(("ring3", "ring0")) >= 5 and passes.count(("ring1", "ring2")) >= 5
    finally:
        traci.close()


def test_road_lookups_refuse_what_is_not_on_the_ring(roads):
    geom = roads["ring"]
    edge = geom.ring_edges[0]
    with pytest.raises(ValueError, match="not a ring edge"):
        edge_pos_to_angle(geom, "exit2", 0, 1.0)
    with pytest.raises(ValueError, match="pos_m must be finite"):
        edge_pos_to_angle(geom, edge, 0, math.nan)
    with pytest.raises(ValueError, match="start_edge"):
        ring_route(geom, 1, start_edge="exit2")
    with pytest.raises(ValueError, match="angle_deg must be finite"):
        angle_to_edge_pos(geom, 0, math.inf)


def test_reference_arc_length_extends_beyond_the_loop(roads):
    # an angle just before 0 or past 360 deg: linear in the angle with the reference radius
    from afep_sumo.sim.road import _reference_s_at_angle

    geom = roads["ring"]
    r0 = geom.lane_radii_m[0]
    s = lambda a: _reference_s_at_angle(geom, a)  # noqa: E731
    assert s(0.0) == pytest.approx(0.0, abs=1e-9)
    assert s(-5.0) == pytest.approx(-math.radians(5.0) * r0, rel=1e-9)
    assert s(365.0) - s(360.0) == pytest.approx(math.radians(5.0) * r0, rel=1e-9)
    assert s(90.0) == pytest.approx(math.radians(90.0) * r0, rel=2e-3)
    assert s(359.999) == pytest.approx(s(360.0), abs=0.01)
