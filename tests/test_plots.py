"""``afep-sumo plot``: the figures of a real run, a batch and a bench, and the data behind them."""

from __future__ import annotations

import math
import os
import stat
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("matplotlib")
from matplotlib.container import BarContainer  # noqa: E402
from matplotlib.image import imread  # noqa: E402

from afep_sumo.app import plots  # noqa: E402
from afep_sumo.app.cli import main  # noqa: E402
from afep_sumo.app.runner import load_road_for  # noqa: E402
from afep_sumo.core.fields import attraction_for_lane, front_repulsion  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "case1.toml"
CASE2 = REPO / "scenarios" / "case2.toml"



def _run(out: Path, scenario: Path, duration: float, seed: int = 0) -> Path:
    code = main(["run", str(scenario), "--controller", "sumo", "--out", str(out), "--quiet",
                 "--seed", str(seed), "--set", f"simulation.duration_s={duration}"])
    assert code == 0
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # Case 2 driven by SUMO's own models: its ego changes lanes (about 5.5 s to 10.8 s), so
    # the figures are drawn around a real lane change, whatever the AFEP planner does today
    return _run(tmp_path_factory.mktemp("plots") / "case2", CASE2, 15.0)


@pytest.fixture(scope="module")
def run(run_dir: Path) -> plots.RunData:
    return plots.load_run(run_dir)


@pytest.fixture(scope="module")
def road(run: plots.RunData):
    return load_road_for(run.scenario)


def _pixels(path: Path) -> tuple[int, int]:
    image = imread(path)
    return image.shape[0], image.shape[1]


def _expected_pixels(name: str) -> tuple[int, int]:
    w, h = plots.FIGURE_SIZES[name]
    return round(h * plots.DPI), round(w * plots.DPI)


def _bars(ax) -> list[BarContainer]:
    return [c for c in ax.containers if isinstance(c, BarContainer)]


def _plot(directory: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> list[Path]:
    code = main(["plot", str(directory), *extra])
    out = capsys.readouterr().out
    assert code == 0
    return [Path(line) for line in out.splitlines()]


# --------------------------------------------------------------------------------------------
# a run
# --------------------------------------------------------------------------------------------


@pytest.mark.sumo
def test_plot_run_writes_the_figures_at_their_fixed_size(
        run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    paths = _plot(run_dir, capsys)
    names = ["trajectories", "fields", "dynamics"]
    assert paths == [run_dir / f"{n}.png" for n in names]  # no snapshots: not Case 3
    for name, path in zip(names, paths, strict=True):
        assert _pixels(path) == _expected_pixels(name)
    assert not list(run_dir.glob("*.tmp")) and not list(run_dir.glob(".*.tmp"))
    umask = os.umask(0o022)
    os.umask(umask)
    assert {stat.S_IMODE(p.stat().st_mode) for p in paths} == {0o666 & ~umask}


@pytest.mark.sumo
def test_snapshots_on_request(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    paths = _plot(run_dir, capsys, "--snapshots")
    assert paths[-1] == run_dir / "snapshots.png"
    assert _pixels(paths[-1]) == _expected_pixels("snapshots")
    # 15 s run: Fig. 5's 10..50 s do not fit, so five evenly spaced steps up to the end
    assert plots.snapshot_times(plots.load_run(run_dir).trace) == pytest.approx(
        [3.0, 6.0, 9.0, 12.0, 15.0])


@pytest.mark.sumo
def test_dynamics_series_are_the_trace_columns(run: plots.RunData) -> None:
    moment = plots.decision_moment(run.trace, run.events)
    fig = plots.plot_dynamics(run, moment)
    ego = run.ego.set_index("time_s")
    columns = ["speed_mps", "accel_mps2", "steer_manoeuvre_deg", "yaw_rate_radps"]
    t0, t1 = plots.dynamics_window(run.ego, moment)
    for ax, column in zip(fig.axes, columns, strict=True):
        line = ax.lines[0]
        t = np.asarray(line.get_xdata(), dtype=float)
        assert t[0] == pytest.approx(t0) and t[-1] == pytest.approx(t1)
        assert np.all(np.diff(t) > 0) and len(t) == round((t1 - t0) / 0.1) + 1
        np.testing.assert_array_equal(line.get_ydata(), ego.loc[t, column].to_numpy(float))
    # the limits of eq. 18 are drawn: acceleration panel holds the scenario's bounds
    levels = {float(np.unique(ln.get_ydata())[0]) for ln in fig.axes[1].lines[1:3]}
    p = run.scenario.planner
    assert levels == {p.accel_max_mps2, p.accel_min_mps2}
    assert t0 == pytest.approx(run.ego.time_s.min())  # nothing before the change is hidden
    assert moment.lane_change is not None and moment.reason == "lane-change start"
    assert 0.0 < moment.lane_change[0] < moment.lane_change[1] < 15.0
    assert t1 == pytest.approx(min(moment.lane_change[1] + plots.DYNAMICS_MARGIN_S,
                                   run.ego.time_s.max()))
    assert moment.reason in fig.get_suptitle()


@pytest.mark.sumo
def test_trajectories_are_the_trace_positions(run: plots.RunData, road) -> None:
    moment = plots.decision_moment(run.trace, run.events)
    fig = plots.plot_trajectories(run, road, moment)
    ax = fig.axes[0]
    vehicles = plots._vehicles(run.trace)
    assert vehicles[0] == ("SV", "ego")
    for line, (vid, role) in zip(ax.lines, vehicles, strict=False):
        v = run.trace[run.trace["vehicle"] == vid].sort_values("time_s")
        np.testing.assert_array_equal(line.get_xdata(), v["x_m"].to_numpy())
        np.testing.assert_array_equal(line.get_ydata(), v["y_m"].to_numpy())
        assert line.get_color() == plots.ROLE_COLOURS[role]
    assert moment.reason in ax.get_title()


@pytest.mark.sumo
def test_field_maps_are_drawn_from_the_rebuilt_scene(run: plots.RunData, road) -> None:
    moment = plots.decision_moment(run.trace, run.events)
    scene, maps, target = plots.field_maps_at(run, road, moment)
    fig = plots.plot_fields(run, road, moment)
    for ax, key in zip(fig.axes[:2], ("U_a", "U_b"), strict=True):  # then U_c, colour bars
        np.testing.assert_array_equal(np.asarray(ax.collections[0].get_array()).ravel(),
                                      maps[key].ravel())
        assert ax.get_aspect() == 1.0  # to scale: the vehicles keep their shape
    # U_c does not vary across the road: drawn as a curve along s at the ego's offset
    np.testing.assert_array_equal(maps["U_c"], np.broadcast_to(maps["U_c"][:1], maps["U_c"].shape))
    j = int(np.argmin(np.abs(maps["d"][:, 0] - scene.ego.frenet.d)))
    np.testing.assert_array_equal(fig.axes[2].lines[0].get_ydata(), maps["U_c"][j, :])
    # the map's U_b peaks just behind the front vehicle, in its lane
    assert scene.front is not None
    ub = maps["U_b"]
    i, j = np.unravel_index(np.argmax(ub), ub.shape)
    assert abs(maps["s"][i, j] - scene.front.frenet.s) < 1.0  # grid step 0.5 m
    assert abs(maps["d"][i, j] - scene.front.frenet.d) < 0.5 * road.info.lane_width
    assert int(maps["lane"][i, j]) == scene.front.lane
    ego_row = run.ego[run.ego["time_s"] == moment.time_s].iloc[0]
    assert target == int(ego_row["candidate_lane"]) - 1


# --------------------------------------------------------------------------------------------
# the scene rebuilt from the trace
# --------------------------------------------------------------------------------------------


@pytest.mark.sumo
def test_rebuilt_scene_reproduces_the_recorded_fields(run: plots.RunData, road) -> None:
    """U_b and U_a(current) of the scene rebuilt from trace.csv equal the values the controller
    logged in the same rows (trace floats carry 7 digits, hence rtol 1e-4)."""
    p = run.scenario.planner
    ego = run.ego.dropna(subset=["u_b"])
    assert len(ego) == 150
    moment = plots.decision_moment(run.trace, run.events)
    for row in ego.itertuples(index=False):
        scene = plots.scene_from_trace(run.trace, row.time_s, run.scenario, road)
        assert scene.time == pytest.approx(row.time_s)
        assert front_repulsion(scene, p) == pytest.approx(row.u_b, rel=1e-4, abs=1e-9)
        assert attraction_for_lane(scene, scene.ego.lane, p) == pytest.approx(
            row.u_a_current, rel=1e-4)
    at = ego[ego["time_s"] == moment.time_s].iloc[0]
    scene = plots.scene_from_trace(run.trace, moment.time_s, run.scenario, road)
    assert front_repulsion(scene, p) == pytest.approx(at["u_b"], rel=1e-4)


@pytest.mark.sumo
def test_rebuilt_scene_at_the_start(run: plots.RunData, road) -> None:
    # Case 2 at t = 0 (Case 1's positions): SV and PV in lane 2 (index 1), PV 10 deg ahead; IV
    # 2 deg ahead and RV 6 deg behind in lane 1 (index 0).
    scene = plots.scene_from_trace(run.trace, 0.0, run.scenario, road)
    assert scene.ego.vid == "SV" and scene.ego.lane == 1
    assert scene.front is not None and scene.front.vid == "PV" and scene.rear is None
    assert scene.adjacent_leaders[0].vid == "IV" and scene.adjacent_followers[0].vid == "RV"
    r_inner = road.geometry.lane_radii_m[1]
    assert scene.front.frenet.s - scene.ego.frenet.s == pytest.approx(
        math.radians(10.0) * road.info.r1, rel=0.02)
    assert scene.adjacent_followers[0].frenet.s < scene.ego.frenet.s
    assert scene.ego.state.speed == pytest.approx(5.0, abs=0.01)
    assert scene.ego.frenet.s_dot == pytest.approx(5.0 * road.info.r1 / r_inner, rel=1e-3)
    assert scene.ref_curvature == pytest.approx(1.0 / road.info.r1, rel=1e-2)
    with pytest.raises(ValueError, match="time_s"):
        plots.scene_from_trace(run.trace, 0.05, run.scenario, road)
    with pytest.raises(ValueError, match="sensing_range_m"):
        plots.scene_from_trace(run.trace, 0.0, run.scenario, road, sensing_range_m=0.0)
    # a short range hides the PV (about 11 m ahead)
    near = plots.scene_from_trace(run.trace, 0.0, run.scenario, road, sensing_range_m=3.0)
    assert near.front is None


def _ego_trace(u_b: list[float], trigger: list[int]) -> pd.DataFrame:
    n = len(u_b)
    return pd.DataFrame({"time_s": np.arange(n) * 0.1, "vehicle": "SV", "role": "ego",
                         "u_b": u_b, "trigger": trigger})


def test_decision_moment_prefers_lane_change_then_trigger_then_max_u_b() -> None:
    trace = _ego_trace([1.0, 3.0, 2.0, 5.0, 4.0], [0, 0, 1, 1, 0])
    none = pd.DataFrame(columns=["time_s", "event"])
    m = plots.decision_moment(trace, none)
    assert (m.time_s, m.lane_change) == (pytest.approx(0.2), None) and "trigger" in m.reason
    events = pd.DataFrame({"time_s": [0.1], "event": ["trigger"]})
    assert plots.decision_moment(trace, events).time_s == pytest.approx(0.1)
    events = pd.DataFrame({"time_s": [0.1, 0.3, 0.4], "event": ["trigger", "lane_change_start",
                                                                  "lane_change_end"]})
    m = plots.decision_moment(trace, events)
    assert m.time_s == pytest.approx(0.3) and m.lane_change == pytest.approx((0.3, 0.4))
    assert m.reason == "lane-change start"
    m = plots.decision_moment(_ego_trace([1.0, 3.0, 2.0, 5.0, 4.0], [0] * 5), none)
    assert m.time_s == pytest.approx(0.3) and "max U_b" in m.reason


# --------------------------------------------------------------------------------------------
# a batch
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def batch_dir(run_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("batch")
    dirs = [run_dir, _run(base / "c1s0", CASE1, 5.0), _run(base / "c1s1", CASE1, 5.0, seed=1)]
    rows = pd.concat([pd.read_csv(d / "summary.csv") for d in dirs], ignore_index=True)
    rows.insert(3, "status", "ok")
    rows.insert(4, "error", "")
    failed = {c: "" for c in rows.columns}
    failed.update(scenario="case2", seed=1, controller="afep", status="failed",
                  error="SimulationError: boom")
    runs = pd.concat([rows, pd.DataFrame([failed])], ignore_index=True)
    runs = runs.sort_values(["scenario", "controller", "seed"], ignore_index=True)  # as a batch
    out = base / "batch"
    out.mkdir()
    runs.to_csv(out / "runs.csv", index=False)
    return out


@pytest.mark.sumo
def test_plot_batch_writes_the_figures(batch_dir: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    paths = _plot(batch_dir, capsys)
    assert [p.name for p in paths] == ["batch_distributions.png", "batch_rates.png"]
    for path in paths:
        assert _pixels(path) == _expected_pixels(path.stem)


@pytest.mark.sumo
def test_batch_distributions_are_the_runs_columns(batch_dir: Path) -> None:
    runs = pd.read_csv(batch_dir / "runs.csv")
    fig = plots.plot_batch_distributions(runs)
    ok = runs[runs["status"] == "ok"]
    scenarios = list(dict.fromkeys(runs["scenario"]))
    controllers = list(dict.fromkeys(runs["controller"]))
    for ax, (column, _) in zip(fig.axes, plots.DISTRIBUTIONS, strict=True):
        k = 0
        for sc in scenarios:  # one group per scenario and controller, per-scenario panels
            for c in controllers:
                points = np.asarray(ax.collections[k].get_offsets())
                sel = ok[(ok.scenario == sc) & (ok.controller == c)][column].to_numpy(float)
                np.testing.assert_allclose(points[:, 1] if len(points) else np.zeros(0),
                                           sel[np.isfinite(sel)])
                k += 1
        labels = [t.get_text() for t in ax.get_xticklabels()]
        assert [lb.split("\n")[0] for lb in labels] == scenarios


def test_batch_distributions_outlier_gets_a_log_axis() -> None:
    rows = [{"scenario": "s", "seed": i, "controller": "afep", "status": "ok",
             "min_gap_m": 4.0 + 0.1 * i, "min_ttc_s": 3.0,
             "max_abs_lat_accel_mps2": 0.8 + 0.01 * i} for i in range(40)]
    rows[5]["max_abs_lat_accel_mps2"] = 52.0  # one SUMO artefact
    fig = plots.plot_batch_distributions(pd.DataFrame(rows))
    scales = [ax.get_yscale() for ax in fig.axes[:3]]
    assert scales == ["linear", "linear", "log"]
    assert "log scale" in fig.axes[2].get_ylabel()


@pytest.mark.sumo
def test_batch_rates_and_their_bars(batch_dir: Path) -> None:
    runs = pd.read_csv(batch_dir / "runs.csv")
    rates = plots.batch_rates(runs)
    sumo_all = rates[(rates["scenario"] == "all") & (rates["controller"] == "sumo")].iloc[0]
    ok = runs[runs["status"] == "ok"]
    k = int((ok["n_lane_changes"] > 0).sum())
    assert k == 1  # the 15 s Case 2 run; the 5 s Case 1 runs end before any lane change
    assert sumo_all["n_ok"] == 3 and sumo_all["lane_change_runs"] == k
    assert sumo_all["lane_change_rate"] == pytest.approx(k / 3)
    assert (sumo_all["lane_change_lo"], sumo_all["lane_change_hi"]) == pytest.approx(
        plots.wilson_interval(k, 3))
    afep = rates[(rates["scenario"] == "case2") & (rates["controller"] == "afep")].iloc[0]
    assert afep["n_runs"] == 1 and afep["n_ok"] == 0 and math.isnan(afep["collision_rate"])
    fig = plots.plot_batch_rates(rates)
    heights = [b.get_height() for b in _bars(fig.axes[1])[0]]
    sumo = rates[rates["controller"] == "sumo"].set_index("scenario")
    assert heights == pytest.approx(
        list(sumo.loc[["case1", "case2", "all"], "lane_change_rate"]))


def test_wilson_interval_against_known_values() -> None:
    # Wilson (1927) score intervals at 95 %, as tabulated by Newcombe (1998)
    assert plots.wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert plots.wilson_interval(3, 10) == pytest.approx((0.1078, 0.6032), abs=1e-4)
    assert plots.wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert plots.wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert all(math.isnan(v) for v in plots.wilson_interval(0, 0))
    with pytest.raises(ValueError):
        plots.wilson_interval(4, 3)


def test_batch_with_a_missing_column_is_bad_input(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    pd.DataFrame({"scenario": ["case1"], "seed": [0], "controller": ["sumo"],
                  "status": ["ok"]}).to_csv(tmp_path / "runs.csv", index=False)
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "runs.csv" in err[0] and "collisions" in err[0]
    assert not list(tmp_path.glob("*.png"))


# --------------------------------------------------------------------------------------------
# bench-optimizers (Fig. 6)
# --------------------------------------------------------------------------------------------


def _optimizers(tmp_path: Path, scale: dict[str, float]) -> Path:
    rows = []
    for method, factor in scale.items():
        for i, problem in enumerate(("p1", "p2", "p3")):
            med = factor * (1.0 + i)
            rows.append({"method": method, "problem": problem, "repeats": 5,
                         "success_rate": 1.0 - 0.1 * i, "time_to_target_median_ms": med,
                         "time_to_target_p75_ms": 1.5 * med, "final_cost_median": 0.1,
                         "evals_median": 100})
    pd.DataFrame(rows).to_csv(tmp_path / "optimizers.csv", index=False)
    return tmp_path


def test_plot_bench_draws_the_median_times(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    bench = _optimizers(tmp_path, {"IPSO": 4.0, "PSO": 5.0, "GA": 38.0, "SQP": 52.0})
    paths = _plot(bench, capsys)
    assert paths == [bench / "optimizers.png"]
    assert _pixels(paths[0]) == _expected_pixels("optimizers")
    first = paths[0].read_bytes()
    _plot(bench, capsys)
    assert paths[0].read_bytes() == first  # deterministic
    summary = plots.optimizer_summary(pd.read_csv(bench / "optimizers.csv"))
    # per-problem medians f, 2f, 3f: their median is 2f, the p75s' median 3f
    assert list(summary["method"]) == ["IPSO", "PSO", "GA", "SQP"]
    assert list(summary["time_median_ms"]) == pytest.approx([8.0, 10.0, 76.0, 104.0])
    assert list(summary["time_p75_ms"]) == pytest.approx([12.0, 15.0, 114.0, 156.0])
    assert list(summary["success_rate"]) == pytest.approx([0.9] * 4)
    fig = plots.plot_optimizers(summary)
    ax = fig.axes[0]
    assert [b.get_height() for b in _bars(ax)[0]] == pytest.approx([8.0, 10.0, 76.0, 104.0])
    assert ax.get_yscale() == "linear"  # spread 13 < 20
    wide = summary.assign(time_median_ms=[1.0, 2.0, 50.0, 80.0])
    assert plots.plot_optimizers(wide).axes[0].get_yscale() == "log"


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("make", "problem"), [
    ("no trace", "a run directory without a trace (trace.csv), which the plots need: batch runs "
                 "write none unless asked (--outputs trace)"),
    ("other", "not a run, batch or bench-optimizers directory"),
    ("missing", "no such directory"),
    ("file", "not a directory"),
])
def test_not_a_plot_directory(tmp_path: Path, make: str, problem: str,
                              capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "d"
    if make == "no trace":
        target.mkdir()
        (target / "summary.csv").write_text("scenario\ncase1\n")  # no trace.csv: not a run
    elif make == "other":
        target.mkdir()
        (target / "notes.txt").write_text("x")
    elif make == "file":
        target.write_text("x")
    assert main(["plot", str(target)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.splitlines() == [f"afep-sumo: {target}: {problem}"]


@pytest.mark.sumo
def test_without_matplotlib_plot_fails_in_one_line(
        run_dir: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    assert main(["plot", str(run_dir)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "matplotlib" in err[0] and "plot" in err[0]


def test_optimizers_figure_uses_the_pooled_medians_and_leaves_room(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench = _optimizers(tmp_path, {"ipso": 4.0, "pso": 5.0, "ga": 38.0})
    pd.DataFrame([{"method": m, "problems": 3, "success_rate": 0.9,
                   "time_to_target_median_ms": t, "time_to_target_p75_ms": 2 * t}
                  for m, t in (("ipso", 1.5), ("pso", 1.2), ("ga", 9.1))]).to_csv(
        bench / "optimizers_summary.csv", index=False)
    _plot(bench, capsys)
    summary = plots.pooled_summary(pd.read_csv(bench / "optimizers_summary.csv"))
    fig = plots.plot_optimizers(summary)
    ax = fig.axes[0]
    assert [b.get_height() for b in _bars(ax)[0]] == pytest.approx([1.5, 1.2, 9.1])
    assert "pooled" in ax.get_title()
    assert ax.get_ylim()[1] >= 1.3 * 18.2  # the labels above the tallest bar fit
    assert [t.get_text() for t in ax.get_xticklabels()] == ["IPSO", "PSO", "GA (DEAP)"]


@pytest.mark.sumo
def test_background_traffic_has_one_legend_entry(run: plots.RunData, road) -> None:
    trace = run.trace.copy()
    extra = trace[trace.vehicle == "IV"].assign(vehicle="H1", role="HDV")
    extra2 = trace[trace.vehicle == "RV"].assign(vehicle="H2", role="HDV")
    busy = plots.RunData(run_dir=run.run_dir, trace=pd.concat([trace, extra, extra2]),
                         events=run.events, summary=run.summary, scenario=run.scenario)
    moment = plots.decision_moment(busy.trace, busy.events)
    ax = plots.plot_trajectories(busy, road, moment).axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels.count("other HDVs (2)") == 1 and not any("H1" in t for t in labels)


def test_a_batch_table_that_is_not_csv_is_bad_input(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "runs.csv").write_bytes(b"\xff\xfe\x00\x81 not text")
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "runs.csv" in err[0] and "cannot be read as CSV" in err[0]
    assert not list(tmp_path.glob("*.png"))


def test_a_figure_that_cannot_be_written_names_its_path_and_leaves_no_temp_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    from afep_sumo import atomic  # the one atomic writer (plots' PNGs go through it)

    fig = plots._figure("optimizers")
    target = tmp_path / "fig.png"

    def full(src: str, dst: str) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "replace", full)
    with pytest.raises(OSError) as info:
        plots.save_figure(fig, target)
    assert info.value.filename == str(target) and info.value.errno == errno.ENOSPC
    assert list(tmp_path.iterdir()) == []

    def interrupted(src: str, dst: str) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        plots.save_figure(fig, target)
    assert list(tmp_path.iterdir()) == []
