"""Scenario files and options: good ones load, bad ones are refused cleanly through the CLI."""

from __future__ import annotations

import tomllib
from dataclasses import replace
from pathlib import Path

import pytest

from afep_sumo.app.cli import main
from afep_sumo.core.params import PlannerParams
from afep_sumo.errors import ConfigError
from afep_sumo.scenario.config import load_scenario
from afep_sumo.scenario.model import dump_toml

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((REPO / "scenarios").glob("*.toml"))

GOOD = """
[scenario]
name = "t"
network = "ring"

[simulation]
duration_s = 1.0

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
"""


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_shipped_scenarios_load_and_round_trip(path: Path, tmp_path: Path) -> None:
    # the effective config written back (--dump-config, scenario.toml of a run) loads into the
    # same scenario: every field equal (but where it was read from), the same hash
    scenario = load_scenario(path)
    written = tmp_path / path.name
    written.write_text(scenario.to_toml())
    again = load_scenario(written)
    assert replace(again, source=scenario.source) == scenario
    assert again.digest() == scenario.digest()
    assert again.to_toml() == scenario.to_toml()  # a fixed point
    assert sum(v.role == "ego" for v in scenario.vehicles) == 1
    # and the digest sees a change of any planner value
    changed = replace(scenario, planner=replace(scenario.planner,
                                                u_c_threshold=scenario.planner.u_c_threshold / 2))
    assert changed.digest() != scenario.digest()


def test_paper_case_tuples() -> None:
    c1 = {v.id: (v.lane, v.angle_deg, v.speed_mps) for v in load_scenario(
        REPO / "scenarios/case1.toml").vehicles}
    assert c1 == {"SV": (2, 0.0, 5.0), "PV": (2, 10.0, 2.0), "IV": (1, 2.0, 1.5),
                  "RV": (1, -6.0, 3.5)}
    c2 = {v.id: (v.lane, v.angle_deg, v.speed_mps) for v in load_scenario(
        REPO / "scenarios/case2.toml").vehicles}
    assert c2 == {"SV": (2, 0.0, 5.0), "PV": (2, 10.0, 2.0), "IV": (1, 2.0, 12.5),
                  "RV": (1, -6.0, 6.0)}


def test_traffic_has_twenty_hdvs_in_both_lanes() -> None:
    s = load_scenario(REPO / "scenarios/traffic.toml")
    hdvs = [v for v in s.vehicles if v.role != "ego"]
    assert len(hdvs) >= 20
    assert {v.lane for v in hdvs} == {1, 2}


def test_defaults_come_from_planner_params(tmp_path: Path) -> None:
    f = tmp_path / "t.toml"
    f.write_text(GOOD)
    s = load_scenario(f)
    assert s.planner == PlannerParams()
    assert s.simulation.step_length_s == 0.1


def test_set_overrides_and_dump(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "t.toml"
    f.write_text(GOOD)
    s = load_scenario(f, ["planner.alpha=0.5", "vehicles.PV.speed_mps=3", "scenario.name=u"])
    assert s.planner.alpha == 0.5
    assert s.vehicles[1].speed_mps == 3.0
    assert s.name == "u"
    assert main(["run", str(f), "--set", "simulation.seed=7", "--dump-config"]) == 0
    dumped = tomllib.loads(capsys.readouterr().out)
    assert dumped["simulation"]["seed"] == 7
    assert dumped["planner"]["alpha"] == PlannerParams().alpha


def test_dump_toml_round_trip() -> None:
    data = {"a": {"x": 1, "y": [1.5, 2.0], "s": 'q"uote', "t": {"k": True}},
            "v": [{"id": "a", "n": 1}, {"id": "b", "n": 2}]}
    assert tomllib.loads(dump_toml(data)) == data


# (replace this text, with this, expected key in the message, expected words)
BAD_EDITS = [
    ('duration_s = 1.0', 'duration_s = -1.0', "simulation.duration_s", "must be in"),
    ('duration_s = 1.0', 'duration_s = "long"', "simulation.duration_s", "must be a number"),
    ('duration_s = 1.0', 'duration_s = 0.15', "simulation.duration_s", "at least 2 steps"),
    ('duration_s = 1.0', 'duration_s = 1.0\nstep = 0.1', "simulation.step", "unknown key"),
    ('network = "ring"', 'network = "nowhere"', "scenario.network", "no network"),
    ('role = "PV"', 'role = "truck"', "vehicles.PV.role", "must be one of"),
    ('lane = 2\nangle_deg = 10.0', 'lane = 3\nangle_deg = 10.0', "vehicles.PV.lane",
     "does not exist"),
    ('angle_deg = 10.0', 'angle_deg = 1.0', "vehicles.PV.angle_deg", "overlaps"),
    ('speed_mps = 2.0', 'speed_mps = -2.0', "vehicles.PV.speed_mps", "must be in"),
    ('id = "PV"', 'id = "SV"', "vehicles[1].id", "duplicate"),
    ('role = "PV"', 'role = "ego"', "vehicles", "exactly one"),
    ('speed_mps = 2.0', 'speed_mps = 2.0\ncolour = "red"', "vehicles.PV.colour", "unknown key"),
    ('[simulation]', '[planner]\nalpha = true\n[simulation]', "planner.alpha",
     "must be a number"),
    ('[simulation]', '[planner]\nn_particles = 2.5\n[simulation]', "planner.n_particles",
     "integer"),
    ('[simulation]', '[planner]\nsteer_reference = "wheel"\n[simulation]',
     "planner.steer_reference", "must be one of"),
    ('[simulation]', '[planner]\nlc_duration_min_s = 45.0\n[simulation]',
     "planner.lc_duration_min_s", "must not exceed"),
    ('[simulation]', '[hdv.car_following]\nsigma = 2.0\n[simulation]',
     "hdv.car_following.sigma", "must be in"),
    ('[simulation]', '[hdv.car_following]\nwobble = 1.0\n[simulation]',
     "hdv.car_following.wobble", "unknown key"),
    ('[simulation]', '[hdv]\ncar_following_model = "Magic"\n[simulation]',
     "hdv.car_following_model", "must be one of"),
    ('speed_mps = 2.0', 'speed_mps = 2.0\nvtype = "bus"', "vehicles.PV.vtype",
     "no vehicle type"),
    ('[scenario]', '[scenari]\nx = 1\n[scenario]', "scenari", "unknown key"),
    ('name = "t"', 'name = "a b"', "scenario.name", "without spaces"),
    ('duration_s = 1.0', 'duration_s = 1.0\nseed = -3', "simulation.seed", "must be in"),
    ('duration_s = 1.0', 'duration_s = 1.0\nseed = 1.5', "simulation.seed", "must be an integer"),
    ('duration_s = 1.0', 'duration_s = nan', "simulation.duration_s", "must be finite"),
    ('network = "ring"', 'network = 3', "scenario.network", "must be a string"),
    ('[simulation]', '[output]\ntrace = "yes"\n[simulation]', "output.trace",
     "must be true or false"),
    ('[simulation]', '[hdv]\ncar_following = 3\n[simulation]', "hdv.car_following",
     "must be a table"),
    ('id = "PV"', 'id = "P V"', "vehicles[1].id", "without spaces, dots or brackets"),
    ('[simulation]', '[planner]\nw_min = 0.95\nw_max = 0.9\n[simulation]', "planner.w_min",
     "must not exceed w_max"),
    ('[simulation]', '[planner]\nlr_m = 2.7\nwheelbase_m = 2.7\n[simulation]', "planner.lr_m",
     "shorter than wheelbase_m"),
]


def _run_cli(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(args)
    err = capsys.readouterr().err
    return code, err


@pytest.mark.parametrize("old,new,key,words", BAD_EDITS, ids=[e[2] + ":" + e[3] for e in BAD_EDITS])
def test_bad_scenario_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str,
                              new: str, key: str, words: str) -> None:
    assert old in GOOD
    f = tmp_path / "bad.toml"
    f.write_text(GOOD.replace(old, new, 1))
    out = tmp_path / "out"
    code, err = _run_cli(["run", str(f), "--out", str(out), "--quiet"], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(f) in lines[0] and key in lines[0] and words in lines[0], lines[0]
    assert "Traceback" not in err
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.toml"]  # nothing written


def test_not_toml_and_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "broken.toml"
    f.write_text("[scenario\nname = 1")
    code, err = _run_cli(["run", str(f)], capsys)
    assert code == 2 and "not valid TOML" in err and str(f) in err
    code, err = _run_cli(["run", str(tmp_path / "absent.toml")], capsys)
    assert code == 2 and "no such file" in err
    latin = tmp_path / "latin.toml"
    latin.write_bytes(GOOD.replace('"t"', '"caf\xe9"').encode("latin-1"))
    code, err = _run_cli(["run", str(latin)], capsys)
    assert code == 2 and "cannot read" in err and str(latin) in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("args,words", [
    (["--set", "planner.alpha"], "expected KEY=VALUE"),
    (["--set", "vehicles.XX.speed_mps=3"], "no vehicle with id"),
    (["--set", "planner.nonsense=3"], "unknown key"),
    (["--set", "simulation=3"], "--set: simulation=3: expected section.key=VALUE"),
    (["--set", "=3"], "--set: =3: expected section.key=VALUE"),
    (["--set", "simulation.duration_s.x=3"], "simulation.duration_s is not a table"),
    (["--set", "nosuch.key=1"], "unknown key"),
    (["--seed", "-1"], "--seed"),
    (["--controller", "magic"], "invalid choice"),
])
def test_bad_options_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                             args: list[str], words: str) -> None:
    f = tmp_path / "t.toml"
    f.write_text(GOOD)
    code, err = _run_cli(["run", str(f), "--out", str(tmp_path / "o"), *args], capsys)
    assert code == 2
    assert words in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


def test_config_error_names_file_key_problem() -> None:
    e = ConfigError("a.toml", "simulation.seed", "must be an integer")
    assert str(e) == "a.toml: simulation.seed: must be an integer"


@pytest.mark.parametrize("edit,args,line_words", [
    ('speed_mps = 2.0', ["--set", "planner.n_particle=20"],
     ["--set: planner.n_particle=20", "unknown key; did you mean 'n_particles'?"]),
    ('speed_mps = 2.0', ["--set", "simulation.duraton_s=3"],
     ["--set: simulation.duraton_s=3", "did you mean 'duration_s'?"]),
    ('speed_mps = 2.0', ["--set", "vehicles.PV.speed_mps=-1"],
     ["--set: vehicles.PV.speed_mps=-1", "must be in"]),
    ('speed_mps = 2.0', ["--set", "planer.alpha=1"],
     ["--set: planer.alpha", "did you mean 'planner'?"]),
])
def test_set_mistakes_are_blamed_on_set(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        edit: str, args: list[str], line_words: list[str]) -> None:
    f = tmp_path / "t.toml"
    f.write_text(GOOD)
    code, err = _run_cli(["run", str(f), "--out", str(tmp_path / "o"), *args], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    for words in line_words:
        assert words in err, err
    assert str(f) not in err


@pytest.mark.parametrize("old,new,words", [
    ('duration_s = 1.0', 'duraton_s = 1.0', "simulation.duraton_s: unknown key; did you mean "
                                            "'duration_s'?"),
    ('speed_mps = 2.0', 'sped_mps = 2.0',
     "vehicles.PV.speed_mps: missing (is 'sped_mps' a misspelling of it?)"),
    ('id = "PV"', 'iid = "PV"', "vehicles[1].id: missing (is 'iid' a misspelling of it?)"),
    ('role = "PV"', 'rol = "PV"', "vehicles.PV.role: missing (one of ego, PV, IV, RV, HDV) "
                                  "(is 'rol' a misspelling of it?)"),
    # a valid key near the missing one is no misspelling: desired_speed_mps for speed_mps
    ('speed_mps = 2.0', 'desired_speed_mps = 2.0', "vehicles.PV.speed_mps: missing\n"),
    ('[[vehicles]]', '[[vehicle]]', "vehicle: unknown key; did you mean 'vehicles'?"),
    ('[[vehicles]]', '[[vehicl]]', "vehicl: unknown key; did you mean 'vehicles'?"),
    ('lane = 2\nangle_deg = 10.0', 'lane = 2\nangle_deg = 10.0\nvtpye = "van"',
     "vehicles.PV.vtpye: unknown key; did you mean 'vtype'?"),
])
def test_file_mistakes_get_did_you_mean(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        old: str, new: str, words: str) -> None:
    f = tmp_path / "t.toml"
    f.write_text(GOOD.replace(old, new, 1))
    code, err = _run_cli(["run", str(f), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and words in err and str(f) in err, err


VAN = GOOD + """
[vtypes.van]
length_m = 7.0
max_speed_mps = 12.0

[[vehicles]]
id = "V1"
role = "HDV"
lane = {lane}
angle_deg = 90.0
speed_mps = {speed}
vtype = "van"
"""


@pytest.mark.parametrize("lane,speed,ok", [
    pytest.param(2, 11.7, True, marks=pytest.mark.sumo), (2, 11.8, False), (2, 12.0, False),
    pytest.param(1, 12.0, True, marks=pytest.mark.sumo)])
def test_start_speed_checked_in_sumo_units(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           lane: int, speed: float, ok: bool) -> None:
    """Issue 10 item 9: SUMO gets speeds in centreline units (x1.023 on the inner lane 2); a
    ground speed under the vType's max that is over it there made SUMO refuse the departure
    with a FatalTraCIError traceback."""
    f = tmp_path / "t.toml"
    f.write_text(VAN.format(lane=lane, speed=speed))
    out = tmp_path / "o"
    code, err = _run_cli(["run", str(f), "--out", str(out), "--quiet", "--controller", "sumo"],
                         capsys)
    if ok:
        assert code == 0, err
        return
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "vehicles.V1.speed_mps" in err and "centreline units" in err and "11.73" in err, err
    assert not out.exists()


def test_random_speeds_checked_in_sumo_units(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """A [random] speed SUMO would refuse on the inner lane is bad input, before any run."""
    text = (REPO / "scenarios" / "random_traffic.toml").read_text().replace(
        "speed_mps = { uniform = [3.0, 8.0] }", "speed_mps = { uniform = [3.0, 12.0] }")
    f = tmp_path / "r.toml"
    f.write_text(text)
    for argv in (["run", str(f)], ["batch", str(f), "--seeds", "0:2"]):
        code, err = _run_cli([*argv, "--out", str(tmp_path / "o"), "--quiet"], capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert "random.hdv.speed_mps" in err and "11.73" in err, err
    assert not (tmp_path / "o").exists()
