"""Lane keeping's car following: IDM, and the ACC model's blend with the constant-acceleration
heuristic (Kesting, Treiber and Helbing 2010) that keeps the ego from over-braking. Every
expected value is computed by hand from the published formulas (shown beside it)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from afep_sumo.core.params import PlannerParams
from afep_sumo.core.planner import _cah_acceleration, idm_acceleration

# a = 1.5, b = 2, T = 1.5 s, s0 = 2 m, delta = 4, c = 0.99 (the defaults), IDM's own form (the
# default is IDM+, checked on its own below)
P = replace(PlannerParams(), idm_form="idm")
PLAIN = replace(P, idm_coolness=0.0)


def test_the_defaults_are_the_ones_the_hand_values_use() -> None:
    d = PlannerParams()
    assert (d.idm_accel_mps2, d.idm_decel_mps2, d.idm_time_gap_s, d.idm_min_gap_m,
            d.idm_delta, d.idm_coolness, d.idm_form) == (1.5, 2.0, 1.5, 2.0, 4.0, 0.99,
                                                         "idm_plus")


def test_free_road_is_the_idm_free_term() -> None:
    # 1.5 (1 - (6/8)^4) = 1.5 * 0.68359375
    assert idm_acceleration(6.0, 8.0, math.inf, 0.0, P) == pytest.approx(1.025390625, rel=1e-12)


def test_plain_idm_behind_a_slower_leader() -> None:
    # s* = 2 + 5 * 1.5 + 5 * 2.5 / (2 sqrt(1.5 * 2)) = 13.10843
    # a = 1.5 ((1 - (5/8)^4) - (13.10843 / 7)^2) = -3.98902
    assert idm_acceleration(5.0, 8.0, 7.0, 2.5, PLAIN) == pytest.approx(-3.98902, abs=1e-5)


def test_the_cah_for_a_leader_at_constant_speed_and_for_one_that_stops_first() -> None:
    # leader keeps its speed: a_l - (v - v_l)^2 / (2 s) = -(2.5^2) / 14
    assert _cah_acceleration(5.0, 2.5, 7.0, 0.0) == pytest.approx(-0.4464286, abs=1e-7)
    # a faster leader at constant speed: nothing to do
    assert _cah_acceleration(5.0, 6.0, 3.0, 0.0) == 0.0
    # a braking leader that stops before the gap closes (v_l (v - v_l) = 4 <= -2 s a_l = 40):
    # v^2 a_l / (v_l^2 - 2 s a_l) = 25 * -2 / (16 + 40)
    assert _cah_acceleration(5.0, 4.0, 10.0, -2.0) == pytest.approx(-0.8928571, abs=1e-7)
    # an accelerating leader pulling away from a slow ego (v_l (v - v_l) = -3 <= -2 s a_l = -3;
    # the effective a_l is min(a_l, a) = 1.5): v^2 a_l / (v_l^2 - 2 s a_l) = 0.25 * 1.5 / (4 - 3)
    assert _cah_acceleration(0.5, 2.0, 1.0, 1.5) == pytest.approx(0.375, abs=1e-12)
    # a braking leader that does not stop first (v_l (v - v_l) = 4 > -2 s a_l = 2):
    # a_l - (v - v_l)^2 / (2 s) = -0.2 - 1 / 10
    assert _cah_acceleration(5.0, 4.0, 5.0, -0.2) == pytest.approx(-0.3, abs=1e-12)


def test_where_idm_over_brakes_the_acc_blend_softens_it() -> None:
    # a_IDM = -3.98902 < a_CAH = -0.44643:
    # 0.01 a_IDM + 0.99 (a_CAH + 2 tanh((a_IDM - a_CAH) / 2)) = -2.35048
    assert idm_acceleration(5.0, 8.0, 7.0, 2.5, P) == pytest.approx(-2.35048, abs=1e-5)


def test_a_faster_vehicle_cutting_in_close_ahead_costs_about_b_not_an_emergency_stop() -> None:
    plain = idm_acceleration(5.0, 8.0, 3.0, -1.0, PLAIN)
    acc = idm_acceleration(5.0, 8.0, 3.0, -1.0, P)
    assert plain < -9.0  # IDM: (s*/s)^2 with s* = 9.64 m at a 3 m gap
    assert -P.idm_decel_mps2 - 0.1 < acc < -P.idm_decel_mps2 + 0.1  # c a_CAH + b tanh(...)


def test_where_idm_is_calmer_than_the_cah_it_is_unchanged() -> None:
    # a slower ego on a long gap: IDM accelerates (1.5 (0.9375 - (8.5774 / 40)^2) = 1.33728),
    # the CAH asks for -(0.5^2) / 80: IDM is kept as it is
    assert idm_acceleration(4.0, 8.0, 40.0, 0.5, P) == idm_acceleration(4.0, 8.0, 40.0, 0.5,
                                                                        PLAIN)
    assert idm_acceleration(4.0, 8.0, 40.0, 0.5, P) == pytest.approx(1.33728, abs=1e-5)


def test_closing_fast_on_a_short_gap_still_brakes_harder_than_the_cah() -> None:
    a_cah = _cah_acceleration(8.0, 2.0, 5.0, 0.0)
    assert a_cah == pytest.approx(-3.6)  # -(6^2) / (2 * 5)
    assert idm_acceleration(8.0, 8.0, 5.0, 6.0, P) < a_cah


def test_idm_plus_takes_the_smaller_term_not_their_difference() -> None:
    plus = replace(PLAIN, idm_form="idm_plus")
    # behind a distant leader at the ego's speed, 7.9 m/s, 82 m: s* = 2 + 7.9 * 1.5 = 13.85;
    # IDM: 1.5 ((1 - (7.9/8)^4) - (13.85/82)^2) = 1.5 (0.0490703 - 0.0285281) = 0.0308134;
    # IDM+: 1.5 min(0.0490703, 1 - 0.0285281) = 0.0736054 (free road: on to 8 m/s)
    assert idm_acceleration(7.9, 8.0, 82.0, 0.0, PLAIN) == pytest.approx(0.0308134, abs=1e-6)
    assert idm_acceleration(7.9, 8.0, 82.0, 0.0, plus) == pytest.approx(0.0736054, abs=1e-6)
    # close behind (the interaction term is the smaller): 1.5 (1 - (13.10843 / 7)^2) = -3.76014
    assert idm_acceleration(5.0, 8.0, 7.0, 2.5, plus) == pytest.approx(-3.76014, abs=1e-5)
    # free road: the free term either way
    assert idm_acceleration(6.0, 8.0, math.inf, 0.0, plus) == pytest.approx(1.025390625)
