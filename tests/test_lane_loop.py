"""``sumo._LaneLoop``, the lane placement's geometry (no SUMO): a point's distance along a lane
polyline and its offset to the left, as SUMO places a lateral offset on the chord the point lies
beside, and the vertex where the point lies outside both chords' perpendiculars. Checked on a
regular octagon of radius 10 m around the origin, driven counterclockwise (its inside on the
left), against values worked out by hand."""

from __future__ import annotations

import math

import pytest

from afep_sumo.sim.sumo import _LaneLoop

R = 10.0
CHORD = 2.0 * R * math.sin(math.radians(22.5))  # every side of the octagon [m]


def _octagon() -> _LaneLoop:
    angles = tuple(45.0 * k for k in range(9))  # the vertices at 0, 45, ..., 360 deg
    xs = tuple(R * math.cos(math.radians(a)) for a in angles)
    ys = tuple(R * math.sin(math.radians(a)) for a in angles)
    along = tuple(CHORD * k for k in range(9))
    # two lanes of four sides each: "a" from 0 to 180 deg, "b" from 180 to 360 deg (side k,
    # from point k - 1 to point k, belongs to lane_ids[k])
    ids = tuple("a" if k <= 4 else "b" for k in range(9))
    starts = tuple(0.0 if k <= 4 else 4 * CHORD for k in range(9))
    return _LaneLoop(angles, xs, ys, along, ids, starts, 8 * CHORD)


def _at(angle_deg: float, radius: float) -> tuple[float, float]:
    return radius * math.cos(math.radians(angle_deg)), radius * math.sin(math.radians(angle_deg))


def test_a_point_beside_a_chord_is_placed_on_it() -> None:
    loop = _octagon()
    apothem = R * math.cos(math.radians(22.5))  # the chord's distance from the centre
    # on the bisector of the second side: its foot is the side's middle
    along, lateral = loop.locate(*_at(67.5, 9.0), 0.0, 0.0)
    assert along == pytest.approx(1.5 * CHORD, abs=1e-12)
    assert lateral == pytest.approx(apothem - 9.0, abs=1e-12)  # inside: to the left
    along, lateral = loop.locate(*_at(67.5, 11.0), 0.0, 0.0)
    assert along == pytest.approx(1.5 * CHORD, abs=1e-12)
    assert lateral == pytest.approx(apothem - 11.0, abs=1e-12)  # outside: to the right


def test_a_point_outside_a_vertex_is_placed_at_the_vertex() -> None:
    """Outside a convex vertex, between the perpendiculars of the two sides, no side has the
    point's foot: SUMO's nearest position is the vertex, on either side of it."""
    loop = _octagon()
    for angle in (44.0, 46.0):
        along, _ = loop.locate(*_at(angle, 12.0), 0.0, 0.0)
        assert along == pytest.approx(CHORD, abs=1e-12)


def test_the_polar_angle_is_only_the_first_guess_of_the_side() -> None:
    """The side is first looked up by the point's polar angle among the shape points' angles;
    where that guess is off (the angles tabulated for the points are not quite theirs), a foot
    past the guessed side's end or before its start moves the point to the neighbouring side."""
    octagon = _octagon()
    angles = list(octagon.angles)
    angles[1] = 65.0  # the vertex at 45 deg tabulated at 65 deg
    loop = _LaneLoop(tuple(angles), octagon.xs, octagon.ys, octagon.along, octagon.lane_ids,
                     octagon.lane_starts, octagon.length)
    for angle in (60.0, 30.0):  # guessed on the first side; the second, the first really
        x, y = _at(angle, 9.5)
        assert loop.locate(x, y, 0.0, 0.0) == pytest.approx(octagon.locate(x, y, 0.0, 0.0),
                                                             abs=1e-12)
    angles = list(octagon.angles)
    angles[1] = 25.0  # tabulated at 25 deg: a point at 30 deg is guessed on the second side
    loop = _LaneLoop(tuple(angles), octagon.xs, octagon.ys, octagon.along, octagon.lane_ids,
                     octagon.lane_starts, octagon.length)
    x, y = _at(30.0, 9.5)
    assert loop.locate(x, y, 0.0, 0.0) == pytest.approx(octagon.locate(x, y, 0.0, 0.0),
                                                         abs=1e-12)


def test_lane_position_names_the_lane_and_the_position_on_it() -> None:
    loop = _octagon()
    assert loop.lane_position(*_at(22.5, 9.0), 0.0, 0.0) == ("a", pytest.approx(0.5 * CHORD))
    lane, pos = loop.lane_position(*_at(202.5, 9.0), 0.0, 0.0)
    assert lane == "b" and pos == pytest.approx(0.5 * CHORD, abs=1e-12)


def test_lane_position_takes_the_lane_of_the_side_the_point_is_placed_on() -> None:
    """The vertex at 180 deg, where lane "a" ends, tabulated at 170 deg: a point at 175 deg is
    guessed on lane "b"'s first side, and placed on lane "a"'s last one."""
    octagon = _octagon()
    angles = list(octagon.angles)
    angles[4] = 170.0
    loop = _LaneLoop(tuple(angles), octagon.xs, octagon.ys, octagon.along, octagon.lane_ids,
                     octagon.lane_starts, octagon.length)
    x, y = _at(175.0, 9.5)
    along, _ = octagon.locate(x, y, 0.0, 0.0)
    assert 3 * CHORD < along < 4 * CHORD  # on the fourth side, lane "a"
    assert loop.lane_position(x, y, 0.0, 0.0) == ("a", pytest.approx(along, abs=1e-12))
