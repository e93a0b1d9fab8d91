"""The geometric safety check on hand-drawn cases: rectangles, contact onsets, gaps and TTC.

Every expected value here is worked out by hand in the comment beside it (no call of the code
under test builds an expectation), so a change of a threshold, a factor or a sign fails.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from afep_sumo.core.safety import (
    bumper_gap_and_ttc,
    contact_onsets,
    lateral_half_extent,
    rectangles_overlap,
)

SQ2 = math.sqrt(2.0)


def overlap(xy_a, h_a, la, wa, xy_b, h_b, lb, wb, margin=0.0) -> bool:
    return bool(rectangles_overlap(xy_a, h_a, la, wa, xy_b, h_b, lb, wb, margin=margin))


# --------------------------------------------------------------------------- lateral reach
@pytest.mark.parametrize("rel_deg,want", [
    (0.0, 0.9),                                  # along the line: half the 1.8 m width
    (90.0, 2.5),                                 # across it: half the 5 m length
    (30.0, 0.5 * (1.8 * 0.75 ** 0.5 + 5.0 * 0.5)),  # cos 30 = sqrt(0.75), sin 30 = 0.5
    (-30.0, 0.5 * (1.8 * 0.75 ** 0.5 + 5.0 * 0.5)),  # turned the other way: the same reach
])
def test_lateral_half_extent_hand_computed(rel_deg, want):
    rel = math.radians(rel_deg)
    assert lateral_half_extent(1.8, 5.0, math.cos(rel), math.sin(rel)) == pytest.approx(want)
    # numpy arrays (the report's path) give the same
    got = lateral_half_extent(np.array([1.8]), np.array([5.0]), np.cos([rel]), np.sin([rel]))
    assert got[0] == pytest.approx(want)


# --------------------------------------------------------------------------- rectangles
@pytest.mark.parametrize("dx,want", [
    (3.0, True),           # 4 m long cars 3 m apart centre to centre: 1 m of overlap
    (3.999, True),         # 1 mm of overlap
    (4.0, True),           # bumpers exactly touching count as contact
    (4.001, False),        # 1 mm apart
    (6.0, False),
    (-3.999, True),        # B behind A: the same, mirrored
    (-4.001, False),
])
def test_in_line_along_the_heading(dx, want):
    # A and B 4 m x 2 m, both heading +x: contact iff |dx| <= 2 + 2.
    assert overlap((0.0, 0.0), 0.0, 4.0, 2.0, (dx, 0.0), 0.0, 4.0, 2.0) is want


@pytest.mark.parametrize("dy,want", [
    (3.0, False),   # two 1.8 m wide cars on lane centres 3 m apart: alongside, no contact
    (1.81, False),  # 1 cm of daylight between the sides
    (1.8, True),    # sides touching: 0.9 + 0.9
    (1.7, True),    # 10 cm side overlap
    (-1.7, True),   # on the other side
    (-1.81, False),
])
def test_alongside_in_the_next_lane(dy, want):
    # 5 m x 1.8 m cars side by side, 1 m staggered along the road
    assert overlap((0.0, 0.0), 0.0, 5.0, 1.8, (1.0, dy), 0.0, 5.0, 1.8) is want


def test_margin_grows_every_half_dimension():
    # 2.0 m between centres of 1.8 m wide cars: 0.2 m of daylight; a 0.1 m margin on each
    # half-width closes it exactly (0.9 + 0.1 + 0.9 + 0.1 = 2.0), 0.09 m does not.
    a, b = ((0.0, 0.0), 0.0, 5.0, 1.8), ((0.0, 2.0), 0.0, 5.0, 1.8)
    assert not overlap(*a, *b)
    assert overlap(*a, *b, margin=0.1)
    assert not overlap(*a, *b, margin=0.09)
    # and along the length: 5 m cars 5.3 m apart (0.3 m of daylight) need 0.15 m each end
    a, b = ((0.0, 0.0), 0.0, 5.0, 1.8), ((5.3, 0.0), 0.0, 5.0, 1.8)
    assert not overlap(*a, *b, margin=0.14) and overlap(*a, *b, margin=0.16)


@pytest.mark.parametrize("heading", [math.pi / 2, -math.pi / 2, 3 * math.pi / 2])
def test_heading_turns_the_length(heading):
    # A 10 m x 1 m heading north: it covers |x| <= 0.5, |y| <= 5.
    # B 1 m x 1 m at (0, 5.4) touches its end; at (5.4, 0) it would touch an unrotated A only.
    a = ((0.0, 0.0), heading, 10.0, 1.0)
    assert overlap(*a, (0.0, 5.4), 0.0, 1.0, 1.0)
    assert overlap(*a, (0.0, -5.4), 0.0, 1.0, 1.0)
    assert not overlap(*a, (5.4, 0.0), 0.0, 1.0, 1.0)
    assert not overlap(*a, (1.01, 0.0), 0.0, 1.0, 1.0)  # 0.5 + 0.5 = 1.0 < 1.01
    assert overlap(*a, (0.99, 0.0), 0.0, 1.0, 1.0)


@pytest.mark.parametrize("a,want", [
    (0.70, True),   # 0.70 * sqrt2 = 0.990 <= 1: the diamond's edge reaches A's corner
    (0.72, False),  # 0.72 * sqrt2 = 1.018 > 1
    (1.00, False),  # the axis-aligned bounding boxes overlap here (1.0 < sqrt2): SAT must not
])
def test_rotated_square_at_a_corner(a, want):
    # A: 4 m x 2 m axis aligned, corner at (2, 1). B: a 2 m square turned 45 deg (a diamond),
    # centred at (2 + a, 1 + a) on the diagonal through A's corner. Along the diagonal's
    # direction (1, 1)/sqrt2, one of B's edge normals, B reaches 1 m from its centre and the
    # corner is a*sqrt2 away: contact iff a <= 1/sqrt2 = 0.7071.
    assert overlap((0.0, 0.0), 0.0, 4.0, 2.0, (2.0 + a, 1.0 + a), math.pi / 4, 2.0, 2.0) is want


def test_both_rotated_crossing_and_parallel():
    # Two 6 m x 1 m sticks crossing at right angles through nearby centres: contact.
    assert overlap((0.0, 0.0), math.pi / 4, 6.0, 1.0, (0.5, 0.5), -math.pi / 4, 6.0, 1.0)
    # Two parallel sticks heading 45 deg, 1.2 m apart across the heading (0.5 + 0.5 < 1.2).
    n = np.array([-1.0, 1.0]) / SQ2  # the normal of heading 45 deg
    assert not overlap((0.0, 0.0), math.pi / 4, 6.0, 1.0, tuple(1.2 * n), math.pi / 4, 6.0, 1.0)
    assert overlap((0.0, 0.0), math.pi / 4, 6.0, 1.0, tuple(0.9 * n), math.pi / 4, 6.0, 1.0)


def test_overlap_broadcasts_over_steps_and_vehicles():
    # ego (T=3 steps) against 2 vehicles: shapes (3, 1, 2) vs (3, 2, 2) -> (3, 2)
    ego = np.array([[[0.0, 0.0]], [[1.0, 0.0]], [[2.0, 0.0]]])
    others = np.array([[[4.5, 0.0], [0.0, 3.0]], [[4.5, 0.0], [0.0, 3.0]],
                       [[4.5, 0.0], [2.0, 1.5]]])
    h_e = np.zeros((3, 1))
    h_o = np.zeros((3, 2))
    got = rectangles_overlap(ego, h_e, 4.0, 2.0, others, h_o, np.array([4.0, 4.0]),
                             np.array([2.0, 2.0]))
    # vehicle 0 at x = 4.5: ego centre 0 (4.5 > 4, apart), 1 (3.5: contact), 2 (2.5: contact)
    # vehicle 1 3 m to the side (> 2), then 1.5 m (< 2): contact at the last step only
    np.testing.assert_array_equal(got, [[False, False], [True, False], [True, True]])


# --------------------------------------------------------------------------- onsets
def test_contact_onsets_count_rising_edges_per_vehicle():
    rec = np.array([
        [False, True],   # vehicle 1 in contact from the first step: one onset
        [True, True],    # vehicle 0 starts: one onset
        [True, False],
        [False, False],
        [True, True],    # both again: two onsets
    ])
    assert contact_onsets(rec) == 4
    assert contact_onsets(np.zeros((10, 3), dtype=bool)) == 0
    assert contact_onsets(np.ones((10, 3), dtype=bool)) == 3  # a lasting contact counts once
    assert contact_onsets(np.zeros((0, 2), dtype=bool)) == 0


# --------------------------------------------------------------------------- gaps and TTC
def test_gap_and_ttc_hand_computed():
    # ds: B's centre ahead (+) or behind (-); lengths 5 + 4 -> half-sum 4.5; widths 1.8 + 1.8.
    ds = np.array([20.0, 20.0, -14.5, 10.0, 4.0, 30.0])
    dd = np.array([0.0, 0.0, 0.5, 1.7, 0.0, 1.9])
    closing = np.array([3.1, -1.0, 2.0, 11.0, 5.0, 10.0])
    gap, ttc = bumper_gap_and_ttc(ds, dd, closing, 5.0, 1.8, 4.0, 1.8)
    # 20 - 4.5 = 15.5 m at 3.1 m/s: 5.0 s; opening: inf; 14.5 - 4.5 = 10 m at 2 m/s: 5.0 s;
    # 10 - 4.5 = 5.5 m at 11 m/s: 0.5 s (1.7 < 1.8: shares lateral space);
    # 4 - 4.5 < 0: overlapping along the road: gap -0.5, TTC inf (contact, not a closing gap);
    # 1.9 m to the side (> 1.8): not sharing lateral space: inf, inf.
    np.testing.assert_allclose(gap, [15.5, 15.5, 10.0, 5.5, -0.5, np.inf])
    np.testing.assert_allclose(ttc, [5.0, np.inf, 5.0, 0.5, np.inf, np.inf])


def test_ttc_lateral_sharing_threshold_is_the_half_widths_sum():
    # widths 2.0 and 1.6: they share lateral space iff |dd| < 1.8
    gap, ttc = bumper_gap_and_ttc(np.array([12.0, 12.0, 12.0]), np.array([1.79, -1.79, 1.8]),
                                  np.array([2.0, 2.0, 2.0]), 4.0, 2.0, 4.0, 1.6)
    np.testing.assert_allclose(gap, [8.0, 8.0, np.inf])
    np.testing.assert_allclose(ttc, [4.0, 4.0, np.inf])


def test_ttc_broadcasts_and_ignores_tiny_closing_speeds():
    ds = np.array([[10.0, -10.0], [10.0, -10.0]])
    closing = np.array([[1e-9, 1.0], [0.5, 0.0]])
    gap, ttc = bumper_gap_and_ttc(ds, np.zeros((2, 2)), closing, 4.0, 1.8,
                                  np.array([4.0, 6.0]), np.array([1.8, 1.8]))
    # gaps 10 - 4 = 6 and 10 - 5 = 5; TTC only where closing: 5 / 1 = 5 and 6 / 0.5 = 12
    np.testing.assert_allclose(gap, [[6.0, 5.0], [6.0, 5.0]])
    np.testing.assert_allclose(ttc, [[np.inf, 5.0], [12.0, np.inf]])


def test_onsets_of_a_single_step_record():
    assert contact_onsets(np.array([[True]])) == 1
    assert contact_onsets(np.array([[False]])) == 0


def test_ttc_at_the_edges_of_its_definition():
    # gap 0.5 m closing at 1 m/s: 0.5 s; bumpers exactly touching (gap 0): contact, not a TTC;
    # a closing speed of exactly 1e-6 m/s counts as not closing
    gap, ttc = bumper_gap_and_ttc(np.array([4.5, 4.0, 10.0]), np.zeros(3),
                                  np.array([1.0, 1.0, 1e-6]), 4.0, 1.8, 4.0, 1.8)
    np.testing.assert_allclose(gap, [0.5, 0.0, 6.0])
    np.testing.assert_allclose(ttc, [0.5, np.inf, np.inf])
