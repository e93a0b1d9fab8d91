"""One headless run: start SUMO, loop observe -> decide -> apply -> step, write the reports.

The stepping loop records a compact snapshot of every vehicle each step (a preallocated array,
so recording costs a few getters per vehicle) and hands the controller a scene built from the
ego's neighbour queries only. Everything derived for the reports (road-frame coordinates of
all vehicles, contact checks, gaps, TTC, ego dynamics) is computed after the loop, vectorised
over the whole run, by :mod:`afep_sumo.metrics`.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from afep_sumo import __version__
from afep_sumo.config import OutputOptions, Scenario, check_against_road
from afep_sumo.controllers import Controller, make_controller
from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.ipso_kernel import warm_up
from afep_sumo.core.scene import RoadInfo
from afep_sumo.errors import SimulationError
from afep_sumo.metrics import RunRecord, build_reports
from afep_sumo.observer import Observer
from afep_sumo.reports import (
    SCHEMA_VERSION,
    discard_dir,
    publish_dir,
    staging_dir,
    with_path,
    write_csv_atomic,
    write_json_atomic,
)
from afep_sumo.sim.adapter import Collision
from afep_sumo.sim.road import RoadGeometry, load_road
from afep_sumo.sim.sumo import SumoSimulator, sumo_version

CONTROLLERS = ("afep", "sumo")
#: The reference path is fitted to SUMO's lane shape with this RMS tolerance [m]: the lane shape
#: is exact to the net file's 1e-6 m, but its junction stubs carry tiny kinks that an
#: interpolating spline turns into curvature spikes of a few per cent.
REFERENCE_SMOOTHING_M = 1e-5


@dataclass(frozen=True)
class RunResult:
    run_dir: Path
    summary: dict[str, Any]


@dataclass(frozen=True)
class Road:
    """The road as both sides need it: SUMO geometry, the reference path, the planner's view."""

    geometry: RoadGeometry
    path: ReferencePath
    info: RoadInfo

    @property
    def centreline_offset(self) -> float:
        """Offset d [m] of SUMO's edge centreline (the middle of the road, spreadType center)."""
        return 0.5 * (self.info.lane_offsets[0] + self.info.lane_offsets[-1])


def load_road_for(scenario: Scenario) -> Road:
    geometry = load_road(scenario.network)
    check_against_road(scenario, tuple(geometry.lane_radii_m))
    path = ReferencePath(geometry.reference, closed=True, smoothing=REFERENCE_SMOOTHING_M)
    r1 = path.length / (2.0 * math.pi)
    info = RoadInfo(
        length=path.length, closed=True, r1=r1,
        lane_offsets=tuple(float(d) for d in geometry.lane_offsets_m),
        lane_width=float(geometry.lane_width_m),
        goal_s=min(r1 * math.radians(scenario.planner.goal_angle_deg), path.length),
    )
    return Road(geometry=geometry, path=path, info=info)


def run(scenario: Scenario, out_dir: Path, *, controller: str = "afep", seed: int | None = None,
        gui: bool = False, command: list[str] | None = None, road: Road | None = None,
        progress: bool = False,
        configure: Callable[[Controller], None] | None = None,
        batch: bool = False) -> RunResult:
    """Run one scenario and write its run directory (atomically: all files or none).

    ``batch`` picks the batch defaults of the outputs the scenario's ``[output]`` leaves unset
    (:data:`afep_sumo.config.BATCH_OUTPUTS`: no fcd, compressed).

    Raises ConfigError (before anything is written) for a scenario that does not fit its
    road, and SimulationError when SUMO or the controller fails. ``configure`` is called with
    the controller before the run starts (a hook for tools, e.g. to capture plans).
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}")
    if seed is not None:
        scenario = scenario.with_seed(seed)
    road = road or load_road_for(scenario)
    out_dir = Path(out_dir)
    output = scenario.output.resolved(batch=batch)
    staging = staging_dir(out_dir)
    try:
        record = _simulate(scenario, road, staging, controller, gui, progress, configure, output)
        reports = build_reports(record)
        if output.trace:
            write_csv_atomic(staging / ("trace.csv.gz" if output.compress else "trace.csv"),
                             reports.trace)
        write_csv_atomic(staging / "events.csv", reports.events)
        write_csv_atomic(staging / "summary.csv", reports.summary_frame())
        write_json_atomic(staging / "run.json", {
            "schema_version": SCHEMA_VERSION,
            "scenario": scenario.name,
            "scenario_file": scenario.source,
            "scenario_hash": scenario.digest(),
            "seed": scenario.simulation.seed,
            "controller": controller,
            "network": scenario.network.name,
            "versions": _versions(),
            "command": command if command is not None else list(sys.argv),
            "sumo_command": record.sumo_command,
            "replay_command": record.replay_command,
            "outputs": {f.name: getattr(output, f.name) for f in fields(output)},
        })
        (staging / "scenario.toml").write_text(scenario.to_toml(), encoding="utf-8")
        publish_dir(staging, out_dir)
    except OSError as exc:  # disk full, say: one line naming the run directory at least
        discard_dir(staging)
        raise with_path(exc, out_dir) from None
    except BaseException:
        discard_dir(staging)
        raise
    return RunResult(run_dir=out_dir, summary=reports.summary)


def _simulate(scenario: Scenario, road: Road, staging: Path, controller_name: str, gui: bool,
              progress: bool, configure: Callable[[Controller], None] | None,
              output: OutputOptions) -> RunRecord:
    sim_cfg = scenario.simulation
    dt = sim_cfg.step_length_s
    n_steps = round(sim_cfg.duration_s / dt)
    ego_controlled = controller_name == "afep"
    ego_id = scenario.ego.id
    if ego_controlled:
        # compile or load the IPSO kernel before the clock runs (once per process)
        warm_up(scenario.planner.kernel)
    sim = SumoSimulator(scenario, road.geometry, staging / "sumo", sim_cfg.seed,
                        ego_controlled=ego_controlled, gui=gui, output=output)
    rng = np.random.default_rng(sim_cfg.seed)
    controller: Controller = make_controller(controller_name, scenario.planner, path=road.path,
                                             rng=rng, dt=dt)
    if configure is not None:
        configure(controller)
    observer = Observer(road.path, road.info, road.centreline_offset, dt, ego_id,
                        ego_controlled=ego_controlled)
    with sim:
        sim.start()
        ids = sim.vehicle_ids()
        snapshots = np.full((n_steps + 1, len(ids), 6), np.nan)
        times = np.zeros(n_steps + 1)
        collisions: list[Collision] = []
        scene = observer.scene(sim)
        controller.setup(sim, scene)
        report_every = max(1, n_steps // 20)
        wall0 = time.perf_counter()
        try:
            for k in range(n_steps):
                times[k] = sim.time
                snapshots[k] = sim.snapshot()
                if k:
                    t_obs = time.perf_counter()
                    scene = observer.scene(sim, snapshots[k])
                    controller.log.observe_times_s.append(time.perf_counter() - t_obs)
                controller.step(scene, sim)
                collisions.extend(sim.step())
                if progress and k % report_every == 0 and sys.stderr.isatty():
                    print(f"\r{scenario.name}: t={sim.time:7.1f}s / {sim_cfg.duration_s:.1f}s",
                          end="", file=sys.stderr, flush=True)
            times[n_steps] = sim.time
            snapshots[n_steps] = sim.snapshot()
        except SimulationError:
            raise
        except Exception as exc:  # SUMO's own exceptions and controller bugs alike
            raise SimulationError(f"run failed at t={sim.time:.1f}s: "
                                  f"{type(exc).__name__}: {exc}") from exc
        wall = time.perf_counter() - wall0
        if progress and sys.stderr.isatty():
            print(file=sys.stderr)
        command = sim.command_line(relative=True)
    sim.finish_outputs()
    roles = {v.id: v.role for v in scenario.vehicles}
    return RunRecord(
        scenario=scenario, controller=controller_name, road=road.info, path=road.path,
        centreline_offset=road.centreline_offset, ids=ids,
        roles=tuple(roles[i] for i in ids), times=times, snapshots=snapshots,
        sumo_collisions=collisions, log=controller.log, wall_time_s=wall,
        sumo_dir=staging / "sumo", sumo_command=command, ego_controlled=ego_controlled,
        replay_command=sim.replay_command(),
    )


def _versions() -> dict[str, str]:
    import numpy
    import pandas
    import scipy

    return {
        "afep_sumo": __version__,
        "sumo": sumo_version(),
        "python": sys.version.split()[0],
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "pandas": pandas.__version__,
    }
