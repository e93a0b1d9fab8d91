"""Randomised scenarios: the [random] table is checked on load, and sampled reproducibly."""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afep_sumo.app.cli import main
from afep_sumo.errors import ConfigError
from afep_sumo.scenario.config import check_against_road, load_scenario, parse_scenario
from afep_sumo.scenario.randomize import Dist, PlacementError, parse_dist, sample_scenario, stream
from afep_sumo.sim.road import load_road

REPO = Path(__file__).resolve().parents[1]
RANDOM_TRAFFIC = REPO / "scenarios" / "random_traffic.toml"

BASE = """
[scenario]
name = "t"
network = "ring"

[vtypes.van]
length_m = 7.0
max_speed_mps = 12.0

[[vehicles]]
id = "SV"
role = "ego"
lane = 2
angle_deg = 0.0
speed_mps = 5.0

[[vehicles]]
id = "PV"
role = "PV"
lane = 2
angle_deg = 10.0
speed_mps = 2.0

[[vehicles]]
id = "H1"
role = "HDV"
lane = 1
angle_deg = 90.0
speed_mps = 4.0
"""

GOOD_RANDOM = """
[random.hdv]
count = { integer = [3, 6] }
speed_mps = { uniform = [2.0, 6.0] }
"""


@pytest.fixture(scope="module")
def radii() -> tuple[float, ...]:
    scenario = load_scenario(RANDOM_TRAFFIC)
    return tuple(float(r) for r in load_road(scenario.network).lane_radii_m)


def _load(tmp_path: Path, random_toml: str):
    f = tmp_path / "r.toml"
    f.write_text(BASE + random_toml)
    return load_scenario(f)


# (the [random] text, the key named in the message, words of the problem)
BAD = [
    ("[random.hdv]\nspeed_mps = 3.0\n", "random.hdv.count", "missing"),
    ("[random.hdv]\ncount = 3\n", "random.hdv.speed_mps", "missing"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\ncolour = 1\n", "random.hdv.colour",
     "unknown key"),
    ("[random.hdv]\ncount = 2.5\nspeed_mps = 3.0\n", "random.hdv.count", "integer"),
    ("[random.hdv]\ncount = { uniform = [1, 4] }\nspeed_mps = 3.0\n", "random.hdv.count",
     "integer"),
    ("[random.hdv]\ncount = 3\nspeed_mps = { uniform = [5.0, 3.0] }\n", "random.hdv.speed_mps",
     "a <= b"),
    ("[random.hdv]\ncount = 3\nspeed_mps = { normal = [5.0, 1.0] }\n", "random.hdv.speed_mps",
     "clip"),
    ("[random.hdv]\ncount = 3\nspeed_mps = { uniform = [5.0, 30.0] }\n",
     "random.hdv.speed_mps", "must lie in [0, 13.89]"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 5.0\nvtype = { choice = ['van'] }\n"
     "desired_speed_mps = 12.5\n", "random.hdv.desired_speed_mps", "must lie in [0, 12]"),
    ("[random.hdv]\ncount = 3\nspeed_mps = { spread = 2.0 }\n", "random.hdv.speed_mps",
     "only for random.hdv.angle_deg"),
    ("[random.hdv]\ncount = 3\nspeed_mps = { triangle = [1, 2] }\n", "random.hdv.speed_mps",
     "exactly one of"),
    ("[random.hdv]\ncount = 3\nspeed_mps = { uniform = [1, 2], clip = [0, 3] }\n",
     "random.hdv.speed_mps", "unknown key 'clip'"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\nlane = { choice = [1, 2], weights = [1] }\n",
     "random.hdv.lane", "weights"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\nvtype = 'truck'\n", "random.hdv.vtype",
     "no vehicle type 'truck'"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\nid_prefix = 'H'\n", "random.hdv.id_prefix",
     "'H1'"),
    ("[random.car_following]\nsigma = { uniform = [0.0, 2.0] }\n", "random.car_following.sigma",
     "must lie in [0, 1]"),
    ("[random.car_following]\nwobble = 1.0\n", "random.car_following.wobble", "unknown key"),
    ("[random.vehicles.XX]\nspeed_mps = 3.0\n", "random.vehicles.XX", "no listed vehicle"),
    ("[random.vehicles.PV]\nlane = { choice = [1.5] }\n", "random.vehicles.PV.lane",
     "integers"),
    ("[random]\nhdvs = 3\n", "random.hdvs", "unknown key; did you mean 'hdv'?"),
    ("[random.hdv]\ncuont = 3\nspeed_mps = 3.0\n", "random.hdv.cuont",
     "unknown key; did you mean 'count'?"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\nzz = 1\n", "random.hdv.zz",
     "unknown key (known: count, "),
    ("[random.vehicles.PV]\nlane = { same_as = 'XX' }\n", "random.vehicles.PV.lane",
     "must name a listed vehicle"),
    ("[random.vehicles.PV]\nlane = { adjacent_to = 2 }\n", "random.vehicles.PV.lane",
     "must name a listed vehicle"),
    ("[random.vehicles.PV]\nlane = { same_as = 'PV' }\n", "random.vehicles.PV.lane",
     "names the vehicle itself"),
    ("[random.vehicles.PV]\nlane = { same_as = 'SV', adjacent_to = 'SV' }\n",
     "random.vehicles.PV.lane", "exactly one of same_as, adjacent_to"),
    ("[random.vehicles.PV]\nlane = { same_as = 'SV', weights = [1] }\n",
     "random.vehicles.PV.lane", "exactly one of same_as, adjacent_to"),
    ("[random.vehicles.SV]\nlane = { adjacent_to = 'H1' }\n[random.vehicles.PV]\n"
     "lane = { same_as = 'SV' }\n", "random.vehicles.PV.lane", "itself relative"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\nlane = { same_as = 'SV' }\n",
     "random.hdv.lane", "exactly one of"),
    ("random = 3\n", "random", "must be a table"),
    ("[random.hdv]\ncount = 3\nspeed_mps = { uniform = [1.0] }\n", "random.hdv.speed_mps",
     "must be an array of two numbers"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\nvtype = 3\n", "random.hdv.vtype",
     "must be a string or { choice = [...] }"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\nvtype = { choice = [] }\n", "random.hdv.vtype",
     "non-empty array of strings"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 'fast'\n", "random.hdv.speed_mps",
     "must be a number or a distribution table"),
    ("[random.hdv]\ncount = { normal = [3, 1] }\nspeed_mps = 3.0\n", "random.hdv.count",
     "is an integer"),
    ("[random.hdv]\ncount = 3\nspeed_mps = { normal = [5.0, -1.0], clip = [0, 9] }\n",
     "random.hdv.speed_mps", "sd >= 0"),
    ("[random.hdv]\ncount = 3\nspeed_mps = { normal = [5.0, 1.0], clip = [9, 0] }\n",
     "random.hdv.speed_mps", "lo <= hi"),
    ("[random.hdv]\ncount = { integer = [1.0, 4.0] }\nspeed_mps = 3.0\n", "random.hdv.count",
     "two integers"),
    ("[random.hdv]\ncount = { integer = [4, 1] }\nspeed_mps = 3.0\n", "random.hdv.count",
     "a <= b"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\nangle_deg = { spread = 180.0 }\n",
     "random.hdv.angle_deg", "in [0, 180)"),
    ("[random]\nhdv = 3\n", "random.hdv", "must be a table"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\nreplace_listed = 1\n",
     "random.hdv.replace_listed", "true or false"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\nmin_clearance_m = -1.0\n",
     "random.hdv.min_clearance_m", "[0, 100]"),
    ("[random.hdv]\ncount = 3\nspeed_mps = 3.0\nid_prefix = 'h v'\n", "random.hdv.id_prefix",
     "without spaces"),
]


@pytest.mark.parametrize(("text", "key", "words"), BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_random_table_is_refused_naming_the_key(tmp_path: Path, text: str, key: str,
                                                    words: str) -> None:
    text = text.replace("'", '"')
    if text.startswith("random = "):
        f = tmp_path / "r.toml"
        f.write_text(text + BASE)
        call = lambda: load_scenario(f)  # noqa: E731
    else:
        call = lambda: _load(tmp_path, text)  # noqa: E731
    with pytest.raises(ConfigError) as info:
        call()
    assert info.value.key == key
    assert words in info.value.problem
    assert info.value.source.endswith("r.toml")


def test_cli_refuses_a_bad_random_table(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "r.toml"
    f.write_text(BASE + "[random.hdv]\ncount = 3\nspeed_mps = { uniform = [5.0, 3.0] }\n")
    assert main(["run", str(f), "--dump-config"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "r.toml: random.hdv.speed_mps: uniform needs a <= b" in err[0]


def test_dump_config_round_trips_the_random_table() -> None:
    s = load_scenario(RANDOM_TRAFFIC)
    again = parse_scenario(tomllib.loads(s.to_toml()), source="x", base_dir=REPO / "scenarios")
    assert again.random == s.random and again.random["hdv"]["angle_deg"] == {"spread": 4.0}
    assert again.digest() == s.digest()


def test_sampling_is_a_function_of_the_seed(radii: tuple[float, ...]) -> None:
    s = load_scenario(RANDOM_TRAFFIC)
    a, b, c = (sample_scenario(s, seed, radii) for seed in (7, 7, 8))
    assert a == b and a.digest() == b.digest()
    assert a != c and a.digest() != c.digest()
    assert a.random == {} and a.simulation.seed == 7
    # the sampled scenario is a plain one: its TOML reloads to the same scenario
    again = parse_scenario(tomllib.loads(a.to_toml()), source="x", base_dir=REPO / "scenarios")
    assert again.vehicles == a.vehicles and again.digest() == a.digest()


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_samples_respect_the_file(seed: int, radii: tuple[float, ...]) -> None:
    s = load_scenario(RANDOM_TRAFFIC)
    x = sample_scenario(s, seed, radii)
    check_against_road(x, radii)  # lanes exist, no start overlaps
    generated = [v for v in x.vehicles if v.id.startswith("rhdv")]
    assert 20 <= len(generated) <= 30
    assert all(3.0 <= v.speed_mps <= 8.0 for v in generated)
    assert {v.vtype for v in generated} <= {"passenger", "van"}
    assert {v.lane for v in generated} <= {1, 2}
    assert all(v.role == "HDV" and -180.0 <= v.angle_deg < 180.0 for v in generated)
    ego, pv = x.vehicles[0], x.vehicles[1]
    assert 4.0 <= ego.speed_mps <= 6.0 and ego.angle_deg == 0.0
    assert 9.0 <= pv.angle_deg <= 15.0 and 1.5 <= pv.speed_mps <= 3.5
    cf = dict(x.hdv.car_following)
    assert 0.1 <= cf["sigma"] <= 0.5 and 0.6 <= cf["tau"] <= 1.6
    # clearance: bumper to bumper at least min_clearance_m (5 m) between any two in a lane
    for i, a in enumerate(x.vehicles):
        for b in x.vehicles[:i]:
            if a.lane == b.lane and (a.id in {g.id for g in generated}):
                arc = math.radians(abs((a.angle_deg - b.angle_deg + 180) % 360 - 180))
                need = 0.5 * (s.vtypes[a.vtype].length_m + s.vtypes[b.vtype].length_m) + 5.0
                assert arc * radii[a.lane - 1] >= need - 1e-6


def test_each_quantity_has_its_own_stream(tmp_path: Path, radii: tuple[float, ...]) -> None:
    a = sample_scenario(_load(tmp_path, GOOD_RANDOM), 3, radii)
    b = sample_scenario(_load(tmp_path, GOOD_RANDOM.replace("[2.0, 6.0]", "[1.0, 9.0]")), 3,
                        radii)
    assert [(v.lane, v.angle_deg) for v in a.vehicles] == [(v.lane, v.angle_deg)
                                                          for v in b.vehicles]
    assert [v.speed_mps for v in a.vehicles[3:]] != [v.speed_mps for v in b.vehicles[3:]]
    # the planner's generator (default_rng(seed)) is not the sampling stream
    assert stream(3, "hdv.speed_mps").random() != np.random.default_rng(3).random()


def test_add_or_replace_the_listed_hdvs(tmp_path: Path, radii: tuple[float, ...]) -> None:
    added = sample_scenario(_load(tmp_path, GOOD_RANDOM), 1, radii)
    assert [v.id for v in added.vehicles[:3]] == ["SV", "PV", "H1"]
    text = GOOD_RANDOM + "replace_listed = true\n"
    replaced = sample_scenario(_load(tmp_path, text), 1, radii)
    assert [v.id for v in replaced.vehicles[:2]] == ["SV", "PV"]
    assert all(v.id.startswith("rhdv") for v in replaced.vehicles[2:])
    assert len(replaced.vehicles) - 2 == len(added.vehicles) - 3


def test_spread_without_jitter_is_even(tmp_path: Path, radii: tuple[float, ...]) -> None:
    text = ("[random.hdv]\ncount = 8\nlane = 1\nangle_deg = { spread = 0.0 }\n"
            "speed_mps = 3.0\nreplace_listed = true\nmin_clearance_m = 0.0\n")
    x = sample_scenario(_load(tmp_path, text), 5, radii)
    angles = np.sort([v.angle_deg for v in x.vehicles if v.lane == 1])
    gaps = np.diff(np.append(angles, angles[0] + 360.0))
    np.testing.assert_allclose(gaps, 45.0, atol=1e-5)


def test_overfull_lane_fails_with_a_reason(tmp_path: Path, radii: tuple[float, ...]) -> None:
    text = "[random.hdv]\ncount = 80\nlane = 1\nspeed_mps = 3.0\n"
    with pytest.raises(PlacementError, match="no free place for rhdv.* in lane 1"):
        sample_scenario(_load(tmp_path, text), 0, radii)


def test_a_nearly_full_lane_takes_a_free_place_that_random_tries_missed(
        radii: tuple[float, ...]) -> None:
    # random_traffic seed 166335797 (found by Hypothesis) and safety_dense seed 93 (the safety
    # study's one failed seed) failed after 200 random tries; the free places left in lane 2
    # were too narrow to hit. Both now sample, without overlaps
    for name, seed in (("random_traffic", 166335797), ("safety_dense", 93)):
        s = load_scenario(REPO / "scenarios" / f"{name}.toml")
        x = sample_scenario(s, seed, radii)
        check_against_road(x, radii)  # lanes exist, no start overlaps
        assert len([v for v in x.vehicles if v.id.startswith("rhdv")]) == (
            30 if name == "random_traffic" else 36)
    # a lane left with no gap of a vehicle's length still fails, saying so
    with pytest.raises(PlacementError, match="leave no gap of its length"):
        sample_scenario(load_scenario(REPO / "scenarios" / "safety_dense.toml"), 1921, radii)


def test_no_random_table_only_sets_the_seed(radii: tuple[float, ...]) -> None:
    s = load_scenario(REPO / "scenarios" / "case1.toml")
    assert sample_scenario(s, 9, radii) == s.with_seed(9)


def test_distributions_match_their_definitions() -> None:
    rng = np.random.default_rng(0)
    n = 40_000
    u = parse_dist("f", "k", {"uniform": [2.0, 4.0]}).draw(rng, n)
    assert u.min() >= 2.0 and u.max() <= 4.0
    assert abs(u.mean() - 3.0) < 0.02 and abs(u.var() - 4.0 / 12.0) < 0.01
    k = parse_dist("f", "k", {"integer": [1, 6]}, integer=True).draw(rng, n)
    assert set(np.unique(k).tolist()) == {1, 2, 3, 4, 5, 6} and abs(k.mean() - 3.5) < 0.05
    c = parse_dist("f", "k", {"choice": ["a", "b"], "weights": [3, 1]}, strings=True).draw(rng, n)
    assert abs(np.mean(c == "a") - 0.75) < 0.01
    g = parse_dist("f", "k", {"normal": [0.0, 1.0], "clip": [-1.0, 1.0]}).draw(rng, n)
    assert g.min() == -1.0 and g.max() == 1.0
    # P(|Z| > 1) of a standard normal lands on the clip bounds
    assert abs(np.mean(np.abs(g) == 1.0) - math.erfc(1 / math.sqrt(2))) < 0.01
    assert parse_dist("f", "k", 2.5).draw(rng, 3).tolist() == [2.5, 2.5, 2.5]
    assert Dist("normal", (0.0, 1.0)).support() == (-math.inf, math.inf)


def test_lane_the_network_lacks_fails_the_sample(tmp_path: Path,
                                                 radii: tuple[float, ...]) -> None:
    text = "[random.hdv]\ncount = 2\nlane = 3\nspeed_mps = 3.0\n"
    s = _load(tmp_path, text)
    with pytest.raises(PlacementError, match="lane 3"):
        sample_scenario(s, 0, radii)
    assert replace(s, random={}) == sample_scenario(replace(s, random={}), 0, radii)


RELATIVE = """
[random.vehicles.SV]
lane = { choice = [1, 2] }

[random.vehicles.PV]
lane = { same_as = "SV" }

[random.vehicles.H1]
lane = { adjacent_to = "SV" }
angle_deg = { uniform = [-3.0, 3.0] }
"""


def test_relative_lanes_follow_the_vehicle_they_name(tmp_path: Path,
                                                     radii: tuple[float, ...]) -> None:
    s = _load(tmp_path, RELATIVE)
    seen = set()
    for seed in range(40):
        x = sample_scenario(s, seed, radii)
        sv, pv, h1 = x.vehicles[:3]
        assert pv.lane == sv.lane and h1.lane == 3 - sv.lane
        check_against_road(x, radii)
        seen.add(sv.lane)
        # the relative lanes draw nothing: the other draws are those of the file without them
        plain = sample_scenario(_load(tmp_path, RELATIVE.replace('lane = { same_as = "SV" }',
                                                                 "")), seed, radii)
        assert plain.vehicles[0] == sv and plain.vehicles[2] == h1
    assert seen == {1, 2}


def test_adjacent_lane_on_more_lanes_and_on_one(tmp_path: Path) -> None:
    s = _load(tmp_path, RELATIVE)
    three = (68.5, 65.5, 62.5)
    for seed in range(10):
        x = sample_scenario(s, seed, three)
        assert x.vehicles[2].lane == x.vehicles[0].lane + 1  # lane + 1 exists
    one_lane = _load(tmp_path, "[random.vehicles.PV]\nlane = { adjacent_to = 'SV' }\n"
                     .replace("'", '"'))
    with pytest.raises(PlacementError, match="no lane adjacent to SV"):
        sample_scenario(replace(one_lane, vehicles=tuple(replace(v, lane=1)
                                                         for v in one_lane.vehicles)),
                        0, (68.5,))


def test_random_traffic_draws_are_unchanged(radii: tuple[float, ...]) -> None:
    """New [random] knobs must not move the draws of existing scenarios (pinned digests)."""
    import hashlib

    s = load_scenario(RANDOM_TRAFFIC)
    pinned = {0: "ea5808ad5cb0e3a8", 1: "35bea05953dbace4", 2: "236d67f718cc844c"}
    for seed, digest in pinned.items():
        x = sample_scenario(s, seed, radii)
        text = repr([(v.id, v.lane, v.angle_deg, v.speed_mps, v.vtype, v.desired_speed_mps)
                     for v in x.vehicles] + list(x.hdv.car_following))
        assert hashlib.sha256(text.encode()).hexdigest()[:16] == digest, seed


SAFETY_FAMILIES = sorted((REPO / "scenarios").glob("safety_*.toml"))
#: the held-out stress families (benchmarks/stress, docs/safety.md): checked alike
STRESS_FAMILIES = sorted((REPO / "benchmarks" / "stress").glob("stress_*.toml"))


def test_there_are_at_least_six_safety_families() -> None:
    assert len(SAFETY_FAMILIES) >= 6


@pytest.mark.parametrize("path", SAFETY_FAMILIES + STRESS_FAMILIES,
                         ids=[p.stem for p in SAFETY_FAMILIES + STRESS_FAMILIES])
def test_safety_family_samples_fit_the_road_and_sumo(path: Path,
                                                     radii: tuple[float, ...]) -> None:
    """Every seed places all vehicles, and start and desired speeds stay below the vTypes'
    max speeds in SUMO's centreline units (above them SUMO refuses the insertion)."""
    s = load_scenario(path)
    assert s.name == path.stem and s.hdv.lane_change
    centreline = [0.5 * (radii[0] + radii[-1]) / r for r in radii]
    for seed in range(60):
        x = sample_scenario(s, seed, radii)
        check_against_road(x, radii)
        ego, pv = x.vehicles[0], x.vehicles[1]
        assert ego.role == "ego" and pv.role == "PV" and pv.lane == ego.lane
        for v in x.vehicles:
            vmax = s.vtypes[v.vtype].max_speed_mps
            for speed in (v.speed_mps, v.desired_speed_mps):
                assert speed * centreline[v.lane - 1] < 0.99 * vmax, (seed, v)
