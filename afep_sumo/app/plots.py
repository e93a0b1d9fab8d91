"""``afep-sumo plot DIR``: the paper's figures, drawn from the CSVs of a run, batch or bench.

A *run* directory (``trace.csv`` + ``summary.csv``) gives the figures of the paper's Figs. 1-5
for that run:

- ``trajectories.png``: every vehicle on the ring (SV red, PV blue, IV purple, RV green), the
  lane-change start marked (Figs. 1a-4a);
- ``fields.png``: U_a (eq. 9), U_b (eq. 10) and U_c (eq. 14) as maps over the road around the
  ego at the moment of the lane change (panels b-d), evaluated by
  :func:`afep_sumo.core.fields.field_maps` on the scene rebuilt from the trace
  (:func:`scene_from_trace`, eqs. 1-2 and 5-6);
- ``dynamics.png``: the ego's speed, acceleration, steering angle and yaw rate over the lane
  change with the limits of eq. 18 drawn;
- ``snapshots.png`` (Case 3, or with ``--snapshots``): the road around the ego at several
  times (Fig. 5).

A *batch* directory (``runs.csv``) gives ``batch_distributions.png`` (minimum gap, minimum TTC and
maximum lateral acceleration per controller) and ``batch_rates.png`` (collision and lane-change
rates with Wilson 95 % intervals). A *bench-optimizers* directory (``optimizers.csv``) gives
``optimizers.png`` (Fig. 6: time to target per method).

Every figure has a fixed size in pixels (:data:`FIGURE_SIZES` at :data:`DPI`), is rendered by
matplotlib's Agg canvas (no display, no pyplot state) and written atomically. matplotlib is the
optional ``plot`` extra; it is imported only inside the plotting functions.
"""

from __future__ import annotations

import argparse
import io
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from afep_sumo.app.runner import load_road_for
from afep_sumo.atomic import write_bytes_atomic
from afep_sumo.core.dynamics import limits
from afep_sumo.core.fields import field_maps
from afep_sumo.core.frenet import unwrap_s
from afep_sumo.core.lanes import paper_lane_to_index
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.scene import Agent, Scene, VehicleState, assemble_scene, road_frame_state
from afep_sumo.errors import ConfigError
from afep_sumo.report.files import check_writable_dir, trace_path
from afep_sumo.report.stats import wilson_interval
from afep_sumo.scenario.config import Scenario, load_scenario

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from afep_sumo.core.road import Road

DPI = 100
#: Figure sizes in inches; at :data:`DPI` the PNG is exactly (100 w) x (100 h) pixels.
FIGURE_SIZES: dict[str, tuple[float, float]] = {
    "trajectories": (8.0, 8.0),
    "fields": (14.0, 8.0),
    "dynamics": (12.0, 8.0),
    "snapshots": (16.0, 4.0),
    "batch_distributions": (14.0, 5.0),
    "batch_rates": (12.0, 5.0),
    "optimizers": (8.0, 5.0),
}
#: The paper's colours (Fig. 5): SV red, PV blue, IV purple, RV green; other traffic grey.
ROLE_COLOURS: dict[str, str] = {"ego": "red", "PV": "blue", "IV": "purple", "RV": "green",
                                "HDV": "grey"}
ROLE_LABELS: dict[str, str] = {"ego": "SV", "PV": "PV", "IV": "IV", "RV": "RV", "HDV": "HDV"}
#: Range of the observer's neighbour queries [m] (the default of
#: ``afep_sumo.control.observer.Observer``).
SENSING_RANGE_M = 100.0
#: Times of the Case 3 snapshots, as in the paper's Fig. 5 [s].
SNAPSHOT_TIMES_S: tuple[float, ...] = (10.0, 20.0, 30.0, 40.0, 50.0)
#: Seconds shown before the lane-change start and after its end in ``dynamics.png``.
DYNAMICS_MARGIN_S = 3.0
#: Window of the field maps around the ego, along s [m].
FIELD_WINDOW_S_M = (-20.0, 40.0)
#: Below this speed the yaw-rate limit mu g / v is drawn at this floor [m/s] (as the metrics).
YAW_LIMIT_SPEED_FLOOR_MPS = 0.1

BAD_DIR = "not a run, batch or bench-optimizers directory"
NO_MATPLOTLIB = ("afep-sumo: plot: matplotlib is not installed; install the 'plot' extra "
                 "(pip install 'afep-sumo[plot]')")


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare this subcommand's arguments on its subparser."""
    parser.add_argument("directory", type=Path,
                        help="a run, batch or bench-optimizers directory; PNGs are written into it")
    parser.add_argument("--snapshots", action="store_true",
                        help="also draw the road snapshots of Fig. 5 for a run (default: Case 3 "
                             "only)")


def command(args: argparse.Namespace) -> int:
    """Run the subcommand; return the exit code (0 ok, 1 failed, 2 bad input)."""
    directory = Path(args.directory)
    kind = detect_kind(directory)
    if kind is None:
        print(f"afep-sumo: {directory}: {_why_not_plottable(directory)}", file=sys.stderr)
        return 2
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print(NO_MATPLOTLIB, file=sys.stderr)
        return 2

    check_writable_dir("plot", directory)  # the PNGs go into it
    if kind == "run":
        paths = plot_run(directory, snapshots=True if args.snapshots else None)
    elif kind == "batch":
        paths = plot_batch(directory)
    else:
        paths = plot_bench(directory)
    for path in paths:
        print(path)
    return 0


def _why_not_plottable(directory: Path) -> str:
    """The problem with a directory :func:`detect_kind` does not recognise, for its one line."""
    if not directory.exists():
        return "no such directory"
    if not directory.is_dir():
        return "not a directory"
    if (directory / "summary.csv").is_file():
        return ("a run directory without a trace (trace.csv), which the plots need: batch "
                "runs write none unless asked (--outputs trace)")
    return BAD_DIR


def detect_kind(directory: Path) -> str | None:
    """``"run"`` (trace.csv + summary.csv), ``"batch"`` (runs.csv), ``"bench"`` (optimizers.csv).

    None for anything else (also a missing directory or a plain file).
    """
    directory = Path(directory)
    if not directory.is_dir():
        return None
    if trace_path(directory).is_file() and (directory / "summary.csv").is_file():
        return "run"
    if (directory / "runs.csv").is_file():
        return "batch"
    if (directory / "optimizers.csv").is_file():
        return "bench"
    return None


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------


def read_table(path: Path, required: Sequence[str]) -> pd.DataFrame:
    """Read a CSV and check it has ``required`` columns (ConfigError naming the file if not)."""
    path = Path(path)
    try:
        frame = pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise ConfigError(str(path), "", f"cannot be read as CSV ({exc})") from exc
    missing = [c for c in required if c not in frame.columns]
    if missing:
        raise ConfigError(str(path), missing[0], "missing column")
    return frame


@dataclass(frozen=True)
class RunData:
    """The reports of one run directory, as read back from its files."""

    run_dir: Path
    trace: pd.DataFrame
    events: pd.DataFrame
    summary: dict[str, Any]
    scenario: Scenario

    @property
    def ego(self) -> pd.DataFrame:
        """The ego's trace rows, in time order."""
        return self.trace[self.trace["role"] == "ego"].sort_values("time_s")


_TRACE_REQUIRED = ("time_s", "vehicle", "role", "x_m", "y_m", "heading_rad", "speed_mps",
                   "accel_mps2", "curvature_1pm", "yaw_rate_radps", "s_m", "d_m", "lane",
                   "u_b", "trigger")


def load_run(run_dir: Path) -> RunData:
    """Read trace.csv, events.csv, summary.csv and scenario.toml of a run directory."""
    run_dir = Path(run_dir)
    trace = read_table(trace_path(run_dir), _TRACE_REQUIRED)
    events_path = run_dir / "events.csv"
    events = (read_table(events_path, ("time_s", "event")) if events_path.is_file()
              else pd.DataFrame(columns=["time_s", "vehicle", "event"]))
    summary = read_table(run_dir / "summary.csv", ()).iloc[0].to_dict()
    scenario = load_scenario(run_dir / "scenario.toml")
    return RunData(run_dir=run_dir, trace=trace, events=events, summary=summary,
                   scenario=scenario)


# --------------------------------------------------------------------------------------------
# the scene at one instant, rebuilt from the trace (eqs. 1-2, 5-6)
# --------------------------------------------------------------------------------------------


def _rows_at(trace: pd.DataFrame, time_s: float) -> pd.DataFrame:
    times = np.unique(trace["time_s"].to_numpy(dtype=float))
    if times.size == 0:
        raise ValueError("trace must not be empty")
    t = times[int(np.argmin(np.abs(times - time_s)))]
    if abs(t - time_s) > 1e-6 * max(1.0, abs(time_s)) + 1e-9:
        raise ValueError(f"time_s {time_s!r} is not a step of the trace (nearest {t!r})")
    return trace[trace["time_s"] == t]


def scene_from_trace(trace: pd.DataFrame, time_s: float, scenario: Scenario, road: Road, *,
                     sensing_range_m: float = SENSING_RANGE_M) -> Scene:
    """The planner's :class:`Scene` at one step of a run, rebuilt from its trace rows.

    The ego and the others are taken from the trace (global state X of eq. 2, road frame of
    eqs. 5-6 with ``s_dot = v cos(theta - psi) / (1 - kappa d)``, ``d_dot = v sin(theta - psi)``
    as the observer computes them); each other vehicle's ``s`` is unwrapped relative to the
    ego's (a vehicle ahead has the larger ``s``). The front/rear are the nearest vehicles ahead
    (``s >= s_ego``) and behind in the ego's lane, the leader/follower of every other lane the
    nearest ahead and behind in it, each only within ``sensing_range_m`` bumper to bumper (the
    range of the observer's SUMO neighbour queries). Lane index = trace ``lane`` - 1.

    Parameters
    ----------
    trace : DataFrame
        trace.csv (:data:`afep_sumo.report.metrics.TRACE_COLUMNS`).
    time_s : float
        A step time of the trace [s].
    scenario : Scenario
        The run's effective scenario (vehicle sizes).
    road : afep_sumo.core.road.Road
        Its ``path`` (reference path) and ``info`` (RoadInfo).
    sensing_range_m : float
        Neighbour range [m], > 0.

    Returns
    -------
    Scene
    """
    if not sensing_range_m > 0.0:
        raise ValueError(f"sensing_range_m must be > 0, got {sensing_range_m!r}")
    rows = _rows_at(trace, time_s)
    ego_rows = rows[rows["role"] == "ego"]
    if len(ego_rows) != 1:
        raise ValueError(f"trace must hold one ego row at t={time_s}, found {len(ego_rows)}")
    rows = pd.concat([ego_rows, rows[rows["role"] != "ego"]])
    path, info = road.path, road.info
    length = path.length
    specs = {v.id: v for v in scenario.vehicles}
    x, y, heading, speed, accel, curv, yaw, s_raw, d = (
        rows[c].to_numpy(dtype=float) for c in ("x_m", "y_m", "heading_rad", "speed_mps",
                                                 "accel_mps2", "curvature_1pm",
                                                 "yaw_rate_radps", "s_m", "d_m"))
    s = unwrap_s(s_raw, s_raw[0], length)
    s[0] = s_raw[0]
    s_wrapped = np.mod(s, length)
    psi, kappa = path.heading(s_wrapped), path.curvature(s_wrapped)
    lanes = paper_lane_to_index(rows["lane"].to_numpy(dtype=int))
    agents = []
    for i, vid in enumerate(rows["vehicle"]):
        vt = scenario.vtype_of(specs[vid])
        agents.append(Agent(
            state=VehicleState(x[i], y[i], heading[i], speed[i], accel[i], curv[i], yaw[i],
                               vt.length_m, vt.width_m),
            frenet=road_frame_state(float(s[i]), float(d[i]), float(speed[i]), float(accel[i]),
                                    float(heading[i]), float(psi[i]), float(kappa[i])),
            lane=int(lanes[i]), vid=str(vid)))
    ego = agents[0]
    return assemble_scene(float(rows["time_s"].iloc[0]), ego, agents[1:], info,
                          float(path.curvature(ego.frenet.s % length)[0]),
                          sensing_range=sensing_range_m, keep_others=False)


# --------------------------------------------------------------------------------------------
# the moment of the lane change
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Moment:
    """The instant the run figures are drawn at, and why that one."""

    time_s: float
    reason: str  # "lane-change start", "first trigger (no lane change)", "max U_b (...)"
    lane_change: tuple[float, float] | None  # (start, end) of the first lane change [s]

    @property
    def label(self) -> str:
        return f"{self.reason}, t = {self.time_s:.1f} s"


def decision_moment(trace: pd.DataFrame, events: pd.DataFrame) -> Moment:
    """The moment of the lane change; else of the first trigger; else of the maximum U_b.

    The lane change is the ego's first ``lane_change_start`` event (and its end the following
    ``lane_change_end``); the trigger is the first ``trigger`` event, or failing that the first
    ego row of the trace whose ``trigger`` column is 1.
    """
    ego = trace[trace["role"] == "ego"].sort_values("time_s")
    if ego.empty:
        raise ValueError("trace must hold ego rows")
    ev = events.sort_values("time_s", kind="stable")
    starts = ev[ev["event"] == "lane_change_start"]["time_s"].to_numpy(dtype=float)
    if starts.size:
        ends = ev[ev["event"] == "lane_change_end"]["time_s"].to_numpy(dtype=float)
        later = ends[ends >= starts[0]]
        end = float(later[0]) if later.size else float(ego["time_s"].iloc[-1])
        return Moment(_snap(ego, starts[0]), "lane-change start", (float(starts[0]), end))
    trig = ev[ev["event"] == "trigger"]["time_s"].to_numpy(dtype=float)
    if not trig.size:
        fired = pd.to_numeric(ego["trigger"], errors="coerce").fillna(0).to_numpy() > 0
        trig = ego["time_s"].to_numpy(dtype=float)[fired]
    if trig.size:
        return Moment(_snap(ego, trig[0]), "first trigger (no lane change)", None)
    u_b = pd.to_numeric(ego["u_b"], errors="coerce").fillna(-np.inf).to_numpy()
    t = float(ego["time_s"].to_numpy(dtype=float)[int(np.argmax(u_b))])
    return Moment(t, "max U_b (no lane change, no trigger)", None)


def _snap(ego: pd.DataFrame, t: float) -> float:
    times = ego["time_s"].to_numpy(dtype=float)
    return float(times[int(np.argmin(np.abs(times - t)))])


# --------------------------------------------------------------------------------------------
# figures of a run
# --------------------------------------------------------------------------------------------


def _figure(name: str) -> Figure:
    """A new Agg-backed figure of the fixed size for ``name`` (no pyplot state)."""
    import matplotlib  # deferred: optional extra [plot], heavy

    matplotlib.use("Agg")
    # deferred: optional extra [plot], heavy
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure  # deferred: optional extra [plot], heavy

    fig = Figure(figsize=FIGURE_SIZES[name], dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG of its fixed size, atomically (:mod:`afep_sumo.atomic`)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    write_bytes_atomic(Path(path), buffer.getvalue())
    return Path(path)


def _vehicle_label(vid: str, role: str) -> str:
    short = ROLE_LABELS.get(role, role)
    return vid if vid == short else f"{vid} ({short})"


def _vehicles(trace: pd.DataFrame) -> list[tuple[str, str]]:
    """(vehicle, role) pairs, the ego first, then in order of first appearance."""
    pairs = trace[["vehicle", "role"]].drop_duplicates("vehicle")
    ordered = sorted(pairs.itertuples(index=False), key=lambda p: p[1] != "ego")
    return [(str(v), str(r)) for v, r in ordered]


def _lane_edges(road: Road) -> list[float]:
    """Offsets d of the lane boundaries [m], sorted."""
    offsets = np.asarray(road.info.lane_offsets)
    half = 0.5 * road.info.lane_width
    return sorted({round(float(v), 9) for v in np.concatenate([offsets - half, offsets + half])})


def plot_trajectories(run: RunData, road: Road, moment: Moment) -> Figure:
    """Every vehicle's path on the ring, the positions at the lane-change start marked.

    ``ax.lines[0..N-1]`` are the vehicles' paths (x_m, y_m of trace.csv), the ego first.
    """
    fig = _figure("trajectories")
    ax = fig.add_subplot()
    rows_now = _rows_at(run.trace, moment.time_s)
    vehicles = _vehicles(run.trace)
    n_hdv = sum(role == "HDV" for _, role in vehicles)
    hdv_labelled = False
    for vid, role in vehicles:
        v = run.trace[run.trace["vehicle"] == vid].sort_values("time_s")
        colour = ROLE_COLOURS.get(role, "grey")
        if role == "HDV":  # one legend entry for the background traffic
            label = "_nolegend_" if hdv_labelled else f"other HDVs ({n_hdv})"
            hdv_labelled = True
        else:
            label = _vehicle_label(vid, role)
        ax.plot(v["x_m"].to_numpy(), v["y_m"].to_numpy(), color=colour,
                lw=2.0 if role == "ego" else (0.8 if role == "HDV" else 1.4),
                alpha=0.6 if role == "HDV" else 1.0,
                zorder=2.5 if role == "ego" else 2, label=label)
    s = np.linspace(0.0, road.path.length, 721)
    for d in _lane_edges(road):
        xy = road.path.to_global(s, np.full_like(s, d))
        ax.plot(xy[:, 0], xy[:, 1], color="0.35", lw=0.8, zorder=0)
    for vid, role in _vehicles(run.trace):
        v = run.trace[run.trace["vehicle"] == vid].sort_values("time_s")
        colour = ROLE_COLOURS.get(role, "grey")
        ax.scatter(v["x_m"].iloc[:1], v["y_m"].iloc[:1], marker="o", s=30, color=colour,
                   edgecolor="k", zorder=3)
        now = rows_now[rows_now["vehicle"] == vid]
        ax.scatter(now["x_m"], now["y_m"], marker="*" if role == "ego" else "D",
                   s=220 if role == "ego" else 50, color=colour, edgecolor="k", zorder=4)
    ax.scatter([], [], marker="o", color="w", edgecolor="k", label="start (t = 0 s)")
    ax.scatter([], [], marker="*", s=150, color="w", edgecolor="k", label=moment.reason)
    _zoom_square(ax, run.trace["x_m"].to_numpy(dtype=float),
                 run.trace["y_m"].to_numpy(dtype=float), margin=10.0)
    ax.set_xlabel("x position [m]")
    ax.set_ylabel("y position [m]")
    ax.set_title(f"{run.scenario.name} ({run.summary.get('controller', '')}): trajectories; "
                 f"markers at {moment.label}", fontsize=10)
    ax.legend(loc="best", fontsize=9)
    ax.grid(alpha=0.3)
    return fig


def _zoom_square(ax: Any, x: np.ndarray, y: np.ndarray, *, margin: float) -> None:
    """Equal-aspect square view of the points' bounding box plus ``margin`` [m]."""
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    cx, cy = 0.5 * (x.min() + x.max()), 0.5 * (y.min() + y.max())
    half = 0.5 * max(x.max() - x.min(), y.max() - y.min()) + margin
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_aspect("equal")


def field_maps_at(run: RunData, road: Road, moment: Moment, *, n_s: int = 181,
                  n_d: int = 61) -> tuple[Scene, dict[str, np.ndarray], int | None]:
    """The scene at ``moment`` and the U_a, U_b, U_c maps over the road around the ego.

    The grid covers ``FIELD_WINDOW_S_M`` along s around the ego and the full road width;
    U_c uses the trace's ``candidate_lane`` at that step (else the best adjacent lane).
    Returns (scene, maps of :func:`~afep_sumo.core.fields.field_maps`, target lane index).
    """

    scene = scene_from_trace(run.trace, moment.time_s, run.scenario, road)
    edges = _lane_edges(road)
    s_grid = scene.ego.frenet.s + np.linspace(*FIELD_WINDOW_S_M, n_s)
    d_grid = np.linspace(edges[0], edges[-1], n_d)
    ego_row = _rows_at(run.ego, moment.time_s)
    cand = pd.to_numeric(ego_row.get("candidate_lane"), errors="coerce")
    target = int(cand.iloc[0]) - 1 if cand is not None and cand.notna().any() else None
    if target is not None and (target == scene.ego.lane
                               or not 0 <= target < len(road.info.lane_offsets)):
        target = None
    maps = field_maps(scene, run.scenario.planner, s_grid, d_grid, target_lane=target,
                      to_global=road.path.to_global)
    return scene, maps, target


def plot_fields(run: RunData, road: Road, moment: Moment) -> Figure:
    """U_a and U_b as maps over the road around the ego, U_c along it (panels b-d).

    The maps are drawn to scale (1 m along the road = 1 m across it), so the vehicles keep
    their shape; U_c does not depend on the lateral position (eq. 14), so it is a curve over
    the longitudinal position. ``fig.axes[0]`` and ``[1]`` hold the U_a and U_b meshes
    (``collections[0]``), ``fig.axes[2]`` the U_c curve (``lines[0]``: U_c along s at the
    ego's lateral offset); the colour bars follow.
    """
    from matplotlib.patches import Rectangle  # deferred: optional extra [plot], heavy

    scene, maps, target = field_maps_at(run, road, moment)
    fig = _figure("fields")
    axes = fig.subplots(3, 1, sharex=True, height_ratios=[1.0, 1.0, 1.3])
    s_rel = maps["s"] - scene.ego.frenet.s
    agents = [scene.ego, *[a for a in (scene.front, scene.rear,
                                       *scene.adjacent_leaders.values(),
                                       *scene.adjacent_followers.values()) if a is not None]]
    roles = dict(zip(run.trace["vehicle"].astype(str), run.trace["role"].astype(str),
                     strict=False))
    ego_row = _rows_at(run.ego, moment.time_s).iloc[0]
    logged = {"U_a": ego_row.get("u_a_current"), "U_b": ego_row.get("u_b"),
              "U_c": ego_row.get("u_c")}
    titles = {"U_a": "(b) lane-keeping attraction $U_a$ (eq. 9)",
              "U_b": "(c) front-vehicle repulsion $U_b$ (eq. 10)",
              "U_c": "(d) lane-change risk $U_c$ (eq. 14)" + (
                  f" of a change into lane {target + 1}" if target is not None else "")}
    for key in titles:
        value = pd.to_numeric(pd.Series([logged[key]]), errors="coerce").iloc[0]
        if pd.notna(value):
            titles[key] += f"; at the SV {value:.3g}"
    for ax, key in zip(axes[:2], ("U_a", "U_b"), strict=True):
        mesh = ax.pcolormesh(s_rel, maps["d"], maps[key], shading="auto", cmap="viridis",
                             norm=_colour_norm(maps[key]))
        fig.colorbar(mesh, ax=ax, label=f"{key} [-]", shrink=0.9, pad=0.01)
        for d in road.info.lane_offsets:
            ax.axhline(d, color="w", lw=0.8, ls="--")
        for d in _lane_edges(road):
            ax.axhline(d, color="w", lw=1.2)
        for a in agents:
            role = roles.get(a.vid, "HDV")
            ds = a.frenet.s - scene.ego.frenet.s
            if not FIELD_WINDOW_S_M[0] - a.state.length < ds < FIELD_WINDOW_S_M[1] + a.state.length:
                continue
            ax.add_patch(Rectangle((ds - 0.5 * a.state.length, a.frenet.d - 0.5 * a.state.width),
                                   a.state.length, a.state.width, facecolor="none",
                                   edgecolor=ROLE_COLOURS.get(role, "grey"), lw=2.0))
            ax.annotate(ROLE_LABELS.get(role, a.vid), (ds, a.frenet.d), color="w",
                        ha="center", va="center", fontsize=8)
        ax.set_aspect("equal")
        ax.set_title(titles[key], fontsize=10)
        ax.set_ylabel("lateral offset d [m]")
    ax = axes[2]
    j = int(np.argmin(np.abs(maps["d"][:, 0] - scene.ego.frenet.d)))
    uc = maps["U_c"][j, :]
    ax.plot(s_rel[j, :], uc, color="tab:purple", lw=1.8, label="$U_c$ with the SV at s")
    ax.axvline(0.0, color=ROLE_COLOURS["ego"], ls=":", lw=1.2, label="SV now")
    ax.axhline(run.scenario.planner.u_c_threshold, color="k", ls="--", lw=1.0,
               label=f"trigger threshold {run.scenario.planner.u_c_threshold:g}")
    positive = uc[np.isfinite(uc) & (uc > 0)]
    if positive.size and positive.max() / positive.min() > 100.0:
        ax.set_yscale("log")
    ax.set_title(titles["U_c"], fontsize=10)
    ax.set_ylabel("$U_c$ [-]")
    ax.set_xlabel("longitudinal position relative to the SV, s - s_SV [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_xlim(float(s_rel.min()), float(s_rel.max()))
    fig.suptitle(f"{run.scenario.name}: fields around the SV at {moment.label}", fontsize=11)
    return fig


def _colour_norm(values: np.ndarray) -> Any:
    """A log colour scale when the map spans more than two decades, else linear (None)."""
    from matplotlib.colors import LogNorm  # deferred: optional extra [plot], heavy

    finite = values[np.isfinite(values)]
    vmax = float(finite.max()) if finite.size else 0.0
    if vmax <= 0.0:
        return None
    positive = finite[finite > 0.0]
    vmin = max(float(positive.min()), vmax * 1e-4)
    return LogNorm(vmin=vmin, vmax=vmax) if vmax / vmin > 100.0 else None


def dynamics_window(ego: pd.DataFrame, moment: Moment) -> tuple[float, float]:
    """[t0, t1] of ``dynamics.png``: from the start of the run (so that nothing before the
    lane change is hidden, such as braking at the start) to the end of the lane change plus a
    margin, else to the moment + 5 s."""
    t = ego["time_s"].to_numpy(dtype=float)
    if moment.lane_change is not None:
        hi = moment.lane_change[1] + DYNAMICS_MARGIN_S
    else:
        hi = moment.time_s + 5.0
    return float(t.min()), min(hi, float(t.max()))


def _limits_for(params: PlannerParams) -> tuple[float, float, str]:
    """(steer limit [deg], mu g [m/s^2], steering column limited)."""

    lim = limits(params)
    column = "steer_manoeuvre_deg" if lim.steer_road else "steer_deg"
    return math.degrees(lim.steer), lim.yaw_accel, column


def _fit_ylim(ax: Any, data: np.ndarray, limits: Sequence[float]) -> None:
    """Show the data and the limit lines, unless a limit would flatten the data (5x off)."""
    data = data[np.isfinite(data)]
    if data.size == 0:
        return
    lo, hi = float(data.min()), float(data.max())
    span = max(hi - lo, 1e-3, 0.05 * max(abs(lo), abs(hi)))
    shown = [v for v in limits if lo - 5.0 * span <= v <= hi + 5.0 * span]
    lo, hi = min([lo, *shown]), max([hi, *shown])
    pad = 0.08 * max(hi - lo, 1e-3)
    ax.set_ylim(lo - pad, hi + pad)


def plot_dynamics(run: RunData, moment: Moment) -> Figure:
    """The ego's speed, acceleration, steering and yaw rate over the lane change, with limits.

    In every panel ``ax.lines[0]`` is the ego's series from trace.csv (time_s against
    speed_mps, accel_mps2, the limited steering column, yaw_rate_radps) over
    :func:`dynamics_window`; the limits of eq. 18 follow as dashed lines.
    """
    p = run.scenario.planner
    steer_lim, mu_g, steer_col = _limits_for(p)
    ego = run.ego
    t0, t1 = dynamics_window(ego, moment)
    w = ego[(ego["time_s"] >= t0 - 1e-9) & (ego["time_s"] <= t1 + 1e-9)]
    t = w["time_s"].to_numpy(dtype=float)
    v = w["speed_mps"].to_numpy(dtype=float)
    yaw_lim = mu_g / np.maximum(np.abs(v), YAW_LIMIT_SPEED_FLOOR_MPS)
    panels: tuple[tuple[str, str, str, list[tuple[np.ndarray, str | None]]], ...] = (
        ("(a) velocity", "speed_mps", "speed v [m/s]",
         [(np.full_like(t, p.max_speed_mps), f"max speed {p.max_speed_mps:g} m/s")]),
        ("(b) acceleration", "accel_mps2", "acceleration a [m/s$^2$]",
         [(np.full_like(t, p.accel_max_mps2), f"limits {p.accel_min_mps2:g}, "
                                               f"{p.accel_max_mps2:g} m/s$^2$"),
          (np.full_like(t, p.accel_min_mps2), None)]),
        ("(c) steering angle" + (" (manoeuvre part)" if steer_col == "steer_manoeuvre_deg"
                                 else ""), steer_col, "steering angle $\\delta$ [deg]",
         [(np.full_like(t, steer_lim), f"$\\pm\\delta_{{max}}$ = {steer_lim:g} deg"),
          (np.full_like(t, -steer_lim), None)]),
        ("(d) yaw rate", "yaw_rate_radps", "yaw rate $\\dot\\psi$ [rad/s]",
         [(yaw_lim, "$\\pm\\mu g / v$"), (-yaw_lim, None)]),
    )
    fig = _figure("dynamics")
    axes = fig.subplots(2, 2, sharex=True).ravel()
    for ax, (title, col, ylabel, lims) in zip(axes, panels, strict=True):
        y = pd.to_numeric(w[col], errors="coerce").to_numpy(dtype=float)
        ax.plot(t, y, color=ROLE_COLOURS["ego"], lw=1.8, label=f"SV {ylabel.split(' [')[0]}")
        limit_lines = [ax.plot(t, values, color="k", ls="--", lw=1.0, label=label)[0]
                       for values, label in lims]
        _fit_ylim(ax, y, [float(np.min(lv)) for lv, _ in lims] + [float(np.max(lv))
                                                                  for lv, _ in lims])
        lo, hi = ax.get_ylim()
        for line in limit_lines:
            values = np.asarray(line.get_ydata(), dtype=float)
            if not line.get_label().startswith("_") and not np.any((values >= lo) & (values <= hi)):
                line.set_label(f"{line.get_label()} (off scale)")
        if moment.lane_change is not None:
            a, b = moment.lane_change
            ax.axvspan(max(a, t0), min(b, t1), color="0.85", zorder=0,
                       label=f"lane change {a:.1f}-{b:.1f} s")
        else:
            ax.axvline(moment.time_s, color="0.4", ls=":", lw=1.2, label=moment.reason)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    for ax in axes[2:]:
        ax.set_xlabel("time t [s]")
    fig.suptitle(f"{run.scenario.name}: SV dynamics, limits of eq. 18 dashed ({moment.label})",
                 fontsize=11)
    return fig


def snapshot_times(trace: pd.DataFrame) -> list[float]:
    """Fig. 5's times (10, 20, ..., 50 s) within the run; else five evenly spaced steps."""
    times = np.unique(trace["time_s"].to_numpy(dtype=float))
    wanted = [t for t in SNAPSHOT_TIMES_S if times[0] <= t <= times[-1]]
    if len(wanted) < len(SNAPSHOT_TIMES_S):
        wanted = list(np.linspace(times[0], times[-1], len(SNAPSHOT_TIMES_S) + 1)[1:])
    return [float(times[int(np.argmin(np.abs(times - t)))]) for t in wanted]


def _footprint(x: float, y: float, heading: float, length: float, width: float) -> np.ndarray:
    """(4, 2) corners of a vehicle's rectangle [m]."""
    c, s = math.cos(heading), math.sin(heading)
    local = np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]]) * (length, width)
    return np.array([x, y]) + local @ np.array([[c, s], [-s, c]])


def plot_snapshots(run: RunData, road: Road, times: Sequence[float]) -> Figure:
    """The road around the SV at several times, vehicles as rectangles (as in Fig. 5)."""
    from matplotlib.patches import Polygon  # deferred: optional extra [plot], heavy

    fig = _figure("snapshots")
    axes = fig.subplots(1, len(times))
    axes = np.atleast_1d(axes)
    specs = {v.id: v for v in run.scenario.vehicles}
    s_all = np.linspace(0.0, road.path.length, 1441)
    edges = [road.path.to_global(s_all, np.full_like(s_all, d)) for d in _lane_edges(road)]
    half = 35.0
    for ax, t in zip(axes, times, strict=True):
        rows = _rows_at(run.trace, t)
        ego = rows[rows["role"] == "ego"].iloc[0]
        for xy in edges:
            ax.plot(xy[:, 0], xy[:, 1], color="0.3", lw=1.0)
        for row in rows.itertuples(index=False):
            vt = run.scenario.vtype_of(specs[row.vehicle])
            corners = _footprint(row.x_m, row.y_m, row.heading_rad, vt.length_m, vt.width_m)
            ax.add_patch(Polygon(corners, closed=True,
                                 facecolor=ROLE_COLOURS.get(row.role, "grey"), edgecolor="k",
                                 lw=0.6, label=_vehicle_label(row.vehicle, row.role)))
        ax.set_xlim(ego.x_m - half, ego.x_m + half)
        ax.set_ylim(ego.y_m - half, ego.y_m + half)
        ax.set_aspect("equal")
        ax.set_title(f"t = {t:g} s", fontsize=10)
        ax.set_xlabel("x [m]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y [m]")
    axes[-1].legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{run.scenario.name}: snapshots around the SV (SV red, PV blue, IV purple, "
                 f"RV green)", fontsize=11)
    return fig


def plot_run(run_dir: Path, *, snapshots: bool | None = None) -> list[Path]:
    """Write the run figures into ``run_dir``; return their paths.

    ``snapshots`` None draws ``snapshots.png`` for Case 3 only (scenario name ``case3``).
    """

    run = load_run(run_dir)
    road = load_road_for(run.scenario)
    moment = decision_moment(run.trace, run.events)
    out = [
        save_figure(plot_trajectories(run, road, moment), run.run_dir / "trajectories.png"),
        save_figure(plot_fields(run, road, moment), run.run_dir / "fields.png"),
        save_figure(plot_dynamics(run, moment), run.run_dir / "dynamics.png"),
    ]
    if snapshots if snapshots is not None else run.scenario.name == "case3":
        fig = plot_snapshots(run, road, snapshot_times(run.trace))
        out.append(save_figure(fig, run.run_dir / "snapshots.png"))
    return out


# --------------------------------------------------------------------------------------------
# batch
# --------------------------------------------------------------------------------------------

RUNS_REQUIRED = ("scenario", "seed", "controller", "status", "collisions", "collisions_sumo",
                 "n_lane_changes", "min_gap_m", "min_ttc_s", "max_abs_lat_accel_mps2")
DISTRIBUTIONS = (
    ("min_gap_m", "minimum gap [m]"),
    ("min_ttc_s", "minimum TTC [s]"),
    ("max_abs_lat_accel_mps2", "max |lateral acceleration| [m/s$^2$]"),
)


def batch_rates(runs: pd.DataFrame) -> pd.DataFrame:
    """Collision and lane-change rates per scenario and controller, with Wilson 95 % intervals.

    Only runs with status ``ok`` count. A run *collides* when the product's own check or SUMO
    found a collision of the ego (``collisions > 0`` or ``collisions_sumo > 0``); it *changes
    lane* when ``n_lane_changes > 0``. With more than one scenario, rows with scenario "all"
    pool the scenarios per controller.

    Returns
    -------
    DataFrame
        scenario, controller, n_runs, n_ok, collision_runs, collision_rate, collision_lo,
        collision_hi, lane_change_runs, lane_change_rate, lane_change_lo, lane_change_hi.
    """
    ok = runs[runs["status"] == "ok"].copy()
    num = {c: pd.to_numeric(ok[c], errors="coerce").fillna(0)
           for c in ("collisions", "collisions_sumo", "n_lane_changes")}
    ok["_collided"] = (num["collisions"] > 0) | (num["collisions_sumo"] > 0)
    ok["_changed"] = num["n_lane_changes"] > 0
    scenarios = list(dict.fromkeys(runs["scenario"].astype(str)))
    controllers = list(dict.fromkeys(runs["controller"].astype(str)))
    groups = [(s, [s]) for s in scenarios]
    if len(scenarios) > 1:
        groups.append(("all", scenarios))
    rows = []
    def where(frame: pd.DataFrame, members: list[str], c: str) -> pd.Series:
        return frame["scenario"].astype(str).isin(members) & (frame["controller"].astype(str) == c)

    for label, members in groups:
        for c in controllers:
            sel_all = where(runs, members, c)
            if not sel_all.any():
                continue
            sel = ok[where(ok, members, c)]
            n = len(sel)
            row: dict[str, Any] = {"scenario": label, "controller": c, "n_runs": int(sel_all.sum()),
                                   "n_ok": n}
            for name, flag in (("collision", "_collided"), ("lane_change", "_changed")):
                k = int(sel[flag].sum())
                lo, hi = wilson_interval(k, n)
                row.update({f"{name}_runs": k, f"{name}_rate": k / n if n else math.nan,
                            f"{name}_lo": lo, f"{name}_hi": hi})
            rows.append(row)
    return pd.DataFrame(rows)


def _controller_colours(controllers: Sequence[str]) -> dict[str, str]:
    palette = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown")
    return {c: palette[i % len(palette)] for i, c in enumerate(controllers)}


#: A panel of ``batch_distributions.png`` gets a log axis when its largest value is this many
#: times its 95th percentile (one outlier would otherwise flatten every box).
OUTLIER_SPREAD = 5.0


def plot_batch_distributions(runs: pd.DataFrame) -> Figure:
    """Box plots of min gap, min TTC and max |a_y| per scenario and controller (ok runs).

    The boxes are grouped by scenario (one panel column per metric, the scenarios side by side
    along x, a colour per controller); a metric whose largest value is more than
    :data:`OUTLIER_SPREAD` times its 95th percentile is drawn on a log axis. In each panel,
    ``ax.collections[i]`` holds the points of the i-th (scenario, controller) group, scenarios
    then controllers in order of first appearance in runs.csv.
    """
    ok = runs[runs["status"] == "ok"]
    scenarios = list(dict.fromkeys(runs["scenario"].astype(str)))
    controllers = list(dict.fromkeys(runs["controller"].astype(str)))
    colours = _controller_colours(controllers)
    fig = _figure("batch_distributions")
    axes = fig.subplots(1, len(DISTRIBUTIONS))
    width = 0.8 / max(len(controllers), 1)
    for ax, (col, label) in zip(axes, DISTRIBUTIONS, strict=True):
        groups = []
        for i, sc in enumerate(scenarios):
            for k, c in enumerate(controllers):
                sel = ok[(ok["scenario"].astype(str) == sc) & (ok["controller"].astype(str) == c)]
                values = pd.to_numeric(sel[col], errors="coerce").to_numpy(dtype=float)
                groups.append((i - 0.4 + width * (k + 0.5), c, values[np.isfinite(values)]))
        for pos, c, values in groups:
            jitter = (np.linspace(-0.3, 0.3, values.size) * width if values.size > 1
                      else np.zeros(values.size))
            ax.scatter(pos + jitter, values, s=10, color=colours[c], alpha=0.5, zorder=3)
        filled = [(p, v) for p, _, v in groups if v.size]
        if filled:
            ax.boxplot([v for _, v in filled], positions=[p for p, _ in filled],
                       widths=width * 0.8, showfliers=False, medianprops={"color": "k"},
                       manage_ticks=False)
        every = np.concatenate([v for _, _, v in groups]) if groups else np.zeros(0)
        scale = ""
        if every.size and (every > 0).all() and every.max() > OUTLIER_SPREAD * max(
                float(np.percentile(every, 95)), 1e-12):
            ax.set_yscale("log")
            scale = " (log scale)"
        per = len(controllers)
        counts = [sum(v.size for _, _, v in groups[i * per:(i + 1) * per])
                  for i in range(len(scenarios))]
        ax.set_xticks(np.arange(len(scenarios)),
                      [f"{sc}\n(n = {n})" for sc, n in zip(scenarios, counts, strict=True)])
        ax.set_xlim(-0.6, len(scenarios) - 0.4)
        ax.set_ylabel(label + scale)
        ax.set_xlabel("scenario")
        ax.set_title(label.split(" [")[0], fontsize=10)
        ax.grid(alpha=0.3, axis="y")
    from matplotlib.patches import Patch  # deferred: optional extra [plot], heavy

    axes[0].legend(handles=[Patch(color=colours[c], label=c) for c in controllers],
                   title="controller", fontsize=8)
    n_bad = int((runs["status"] != "ok").sum())
    fig.suptitle(f"batch: {len(ok)} ok runs" + (f", {n_bad} failed or timed out (not shown)"
                                                 if n_bad else ""), fontsize=11)
    return fig


def plot_batch_rates(rates: pd.DataFrame) -> Figure:
    """Bars of the collision and lane-change rates with their Wilson 95 % intervals.

    In each panel the i-th ``BarContainer`` of ``ax.containers`` is controller i's bars
    (heights = the rates of :func:`batch_rates`), grouped by scenario.
    """
    fig = _figure("batch_rates")
    axes = fig.subplots(1, 2, sharey=True)
    scenarios = list(dict.fromkeys(rates["scenario"]))
    controllers = list(dict.fromkeys(rates["controller"]))
    colours = _controller_colours(controllers)
    width = 0.8 / max(len(controllers), 1)
    x = np.arange(len(scenarios))
    for ax, (name, title) in zip(axes, (("collision", "collision rate"),
                                        ("lane_change", "lane-change rate")), strict=True):
        for i, c in enumerate(controllers):
            sub = rates[rates["controller"] == c].set_index("scenario").reindex(scenarios)
            rate = sub[f"{name}_rate"].to_numpy(dtype=float)
            lo = sub[f"{name}_lo"].to_numpy(dtype=float)
            hi = sub[f"{name}_hi"].to_numpy(dtype=float)
            err = np.maximum(np.nan_to_num(np.vstack([rate - lo, hi - rate])), 0.0)
            xs = x - 0.4 + width * (i + 0.5)
            ax.bar(xs, np.nan_to_num(rate), width=width * 0.9, yerr=err, capsize=4,
                   color=colours[c], label=c)
            for xi, k, n in zip(xs, sub[f"{name}_runs"], sub["n_ok"], strict=True):
                if pd.notna(n):
                    text = f"{int(k)}/{int(n)}" if n > 0 else "no ok\nruns"
                    ax.annotate(text, (xi, 1.02), ha="center", fontsize=8)
        ax.set_xticks(x, scenarios)
        ax.set_ylim(0.0, 1.1)
        ax.set_xlabel("scenario")
        ax.set_title(f"{title} (Wilson 95 % interval)", fontsize=10)
        ax.grid(alpha=0.3, axis="y")
    axes[0].set_ylabel("fraction of ok runs [-]")
    axes[0].legend(title="controller", fontsize=8)
    return fig


def plot_batch(batch_dir: Path) -> list[Path]:
    """Write ``batch_distributions.png`` and ``batch_rates.png`` into ``batch_dir``."""
    batch_dir = Path(batch_dir)
    runs = read_table(batch_dir / "runs.csv", RUNS_REQUIRED)
    return [
        save_figure(plot_batch_distributions(runs), batch_dir / "batch_distributions.png"),
        save_figure(plot_batch_rates(batch_rates(runs)), batch_dir / "batch_rates.png"),
    ]


# --------------------------------------------------------------------------------------------
# bench-optimizers (Fig. 6)
# --------------------------------------------------------------------------------------------

OPTIMIZERS_REQUIRED = ("method", "problem", "repeats", "success_rate",
                       "time_to_target_median_ms", "time_to_target_p75_ms")
#: Use a log axis when the largest bar is this many times the smallest.
LOG_SPREAD = 20.0


def optimizer_summary(frame: pd.DataFrame) -> pd.DataFrame:
    """Per method: the median over problems of the per-problem median (and p75) time to target.

    Used when only ``optimizers.csv`` exists; ``afep-sumo bench-optimizers`` also writes
    ``optimizers_summary.csv`` (the pooled medians of the README), which
    :func:`pooled_summary` reads and :func:`plot_bench` prefers.

    Returns
    -------
    DataFrame
        method (in order of first appearance), n_problems, time_median_ms, time_p75_ms,
        success_rate (mean over problems), and ``statistic`` naming what the medians are.
    """
    rows = []
    for method in dict.fromkeys(frame["method"].astype(str)):
        sub = frame[frame["method"].astype(str) == method]
        med = pd.to_numeric(sub["time_to_target_median_ms"], errors="coerce")
        p75 = pd.to_numeric(sub["time_to_target_p75_ms"], errors="coerce")
        rows.append({"method": method, "n_problems": int(sub["problem"].nunique()),
                     "time_median_ms": float(med.median()) if med.notna().any() else math.nan,
                     "time_p75_ms": float(p75.median()) if p75.notna().any() else math.nan,
                     "success_rate": float(pd.to_numeric(sub["success_rate"],
                                                         errors="coerce").mean()),
                     "statistic": "median over problems of the per-problem medians"})
    return pd.DataFrame(rows)


def pooled_summary(frame: pd.DataFrame) -> pd.DataFrame:
    """:func:`optimizer_summary`'s columns from ``optimizers_summary.csv`` (pooled runs)."""
    return pd.DataFrame({
        "method": frame["method"].astype(str),
        "n_problems": pd.to_numeric(frame["problems"], errors="coerce"),
        "time_median_ms": pd.to_numeric(frame["time_to_target_median_ms"], errors="coerce"),
        "time_p75_ms": pd.to_numeric(frame["time_to_target_p75_ms"], errors="coerce"),
        "success_rate": pd.to_numeric(frame["success_rate"], errors="coerce"),
        "statistic": "median over all runs pooled (as in the README)",
    })


#: Optimiser names for the figure.
METHOD_LABELS = {"ipso": "IPSO", "pso": "PSO", "ga": "GA (DEAP)", "active_set": "SLSQP",
                 "differential_evolution": "DE", "ipso_tuned": "IPSO tuned",
                 "pso_tuned": "PSO tuned"}


def plot_optimizers(summary: pd.DataFrame) -> Figure:
    """Fig. 6: bars of the median time to target per method, the p75 as an error bar.

    The ``BarContainer`` in ``ax.containers`` holds the bars (heights =
    ``summary.time_median_ms``, NaN drawn as 0). The axis leaves room above the tallest
    label, so no label reaches the title.
    """
    fig = _figure("optimizers")
    ax = fig.add_subplot()
    x = np.arange(len(summary))
    med = summary["time_median_ms"].to_numpy(dtype=float)
    p75 = summary["time_p75_ms"].to_numpy(dtype=float)
    err = np.vstack([np.zeros_like(med), np.nan_to_num(np.maximum(p75 - med, 0.0),
                                                       posinf=0.0)])
    colours = ["tab:red" if m.upper().startswith("IPSO") else "tab:blue"
               for m in summary["method"]]
    ax.bar(x, np.nan_to_num(med), yerr=err, capsize=5, color=colours)
    finite = med[np.isfinite(med) & (med > 0)]
    log = bool(finite.size and finite.max() / finite.min() > LOG_SPREAD)
    if log:
        ax.set_yscale("log")
    tops = np.where(np.isfinite(p75), np.fmax(p75, med), med)
    for xi, m, top, s in zip(x, med, tops, summary["success_rate"], strict=True):
        text = "n/a" if not np.isfinite(m) else f"{m:.3g} ms"
        ax.annotate(f"{text}\nsuccess {s:.0%}" if np.isfinite(s) else text,
                    (xi, top if np.isfinite(top) and top > 0 else 0.0), xytext=(0, 4),
                    textcoords="offset points", ha="center", va="bottom", fontsize=8)
    shown = tops[np.isfinite(tops) & (tops > 0)]
    if shown.size:  # headroom for the two-line labels above the tallest bar
        ax.set_ylim(top=float(shown.max()) * (4.0 if log else 1.3))
    names = [METHOD_LABELS.get(m, m) for m in summary["method"]]
    ax.set_xticks(x, names, rotation=25, ha="right")
    ax.set_xlabel("optimiser")
    statistic = str(summary["statistic"].iloc[0]) if "statistic" in summary and len(
        summary) else "median"
    ax.set_ylabel("time to target [ms]" + (" (log scale)" if log else ""))
    ax.set_title(f"Fig. 6: computation time to convergence\nbars: {statistic}; "
                 "error bar to the 75th percentile", fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    return fig


def plot_bench(bench_dir: Path) -> list[Path]:
    """Write ``optimizers.png`` (Fig. 6) into ``bench_dir``."""
    bench_dir = Path(bench_dir)
    frame = read_table(bench_dir / "optimizers.csv", OPTIMIZERS_REQUIRED)
    pooled = bench_dir / "optimizers_summary.csv"
    summary = (pooled_summary(read_table(pooled, ("method", "problems", "success_rate",
                                                  "time_to_target_median_ms",
                                                  "time_to_target_p75_ms")))
               if pooled.is_file() else optimizer_summary(frame))
    return [save_figure(plot_optimizers(summary), bench_dir / "optimizers.png")]
