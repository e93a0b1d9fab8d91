"""The planner's parameters: every field declared with its concept, unit, range and meaning, and
checked against that declaration on construction."""

from __future__ import annotations

import math
from dataclasses import fields, replace

import pytest

from afep_sumo.core.params import CONCEPTS, ParamError, PlannerParams, param_specs


def test_every_field_is_declared_with_unit_range_and_meaning() -> None:
    specs = param_specs()
    assert list(specs) == [f.name for f in fields(PlannerParams)]
    for name, spec in specs.items():
        assert spec.group.concept in CONCEPTS, name
        assert spec.doc.strip(), f"{name}: no meaning"
        if spec.choices is None:
            assert spec.unit, f"{name}: no unit ('-' for none)"
            assert spec.lo < spec.hi, name


def test_the_defaults_are_within_their_ranges() -> None:
    p = PlannerParams()
    for name, spec in param_specs().items():
        value = getattr(p, name)
        if spec.choices is not None:
            assert value in spec.choices
        else:
            assert spec.lo <= value <= spec.hi and not (spec.lo_open and value == spec.lo)


def test_the_concepts_partition_the_parameters() -> None:
    p = PlannerParams()
    groups = [p.concept(c) for c in CONCEPTS]
    assert all(groups), "a concept without parameters"
    names = [n for g in groups for n in g]
    assert sorted(names) == sorted(f.name for f in fields(PlannerParams))
    assert p.concept("ipso")["n_particles"] == p.n_particles
    with pytest.raises(ValueError, match="unknown concept"):
        p.concept("nope")


@pytest.mark.parametrize(("change", "message"), [
    ({"n_particles": 0}, r"planner\.n_particles: must be in \[1, 10000\], got 0"),
    ({"desired_speed_mps": 0.0}, r"planner\.desired_speed_mps: must be in \(0, 70\]"),
    ({"alpha": math.nan}, r"planner\.alpha: must be finite"),
    ({"gamma0": math.inf}, r"planner\.gamma0: must be finite"),
    ({"accel_min_mps2": 1.0}, r"planner\.accel_min_mps2: must be in \[-50, 0\]"),
    ({"kernel": "fortran"}, r"planner\.kernel: must be one of auto, numba, numpy"),
    ({"w_min": 0.95}, r"planner\.w_min: must not exceed w_max"),
    ({"lc_duration_min_s": 40.0}, r"planner\.lc_duration_min_s: must not exceed"),
    ({"lr_m": 2.7}, r"planner\.lr_m: must be shorter than wheelbase_m"),
])
def test_a_bad_value_raises_naming_the_parameter(change: dict, message: str) -> None:
    with pytest.raises(ParamError, match=message) as err:
        PlannerParams(**change)
    assert err.value.name == next(iter(change))
    with pytest.raises(ParamError, match=message):  # replace() constructs, so it checks too
        replace(PlannerParams(), **change)
