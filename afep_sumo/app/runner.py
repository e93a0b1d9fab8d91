"""One headless run: start SUMO, run the loop (:mod:`afep_sumo.control.loop`), write the reports.

The loop hands the controller a scene built from the ego's neighbour queries and records a
compact snapshot of every vehicle each step. Everything derived for the reports (road-frame
coordinates of all vehicles, contact checks, gaps, TTC, ego dynamics) is computed after the
loop, vectorised over the whole run, by :mod:`afep_sumo.report.metrics`.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas
import scipy

from afep_sumo import __version__
from afep_sumo.control.controller import Controller
from afep_sumo.control.loop import AutomatedVehicle, run_loop
from afep_sumo.control.observer import Observer
from afep_sumo.control.registry import controller_class, make_controller
from afep_sumo.core.ipso_kernel import warm_up
from afep_sumo.report.files import (
    RUN_MARKER,
    SCHEMA_VERSION,
    discard_dir,
    publish_dir,
    staging_dir,
    with_path,
    write_csv_atomic,
    write_json_atomic,
)
from afep_sumo.report.metrics import RunRecord, build_reports
from afep_sumo.scenario.config import check_against_road
from afep_sumo.scenario.model import Scenario
from afep_sumo.sim.adapter import Simulator
from afep_sumo.sim.road import RingRoad, load_ring_road
from afep_sumo.sim.setup import OutputOptions
from afep_sumo.sim.sumo import SumoSimulator, sumo_version


@dataclass(frozen=True)
class RunResult:
    run_dir: Path
    summary: dict[str, Any]


def load_road_for(scenario: Scenario) -> RingRoad:
    """The scenario's road with its goal, after checking the scenario fits it (ConfigError)."""
    road = load_ring_road(scenario.network)
    check_against_road(scenario, road.lane_radii_m)
    return road.with_goal(scenario.planner.goal_angle_deg)


def run(scenario: Scenario, out_dir: Path, *, controller: str = "afep", seed: int | None = None,
        gui: bool = False, command: list[str] | None = None, road: RingRoad | None = None,
        progress: bool = False,
        configure: Callable[[Controller], None] | None = None,
        batch: bool = False) -> RunResult:
    """Run one scenario and write its run directory (atomically: all files or none).

    ``batch`` picks the batch defaults of the outputs the scenario's ``[output]`` leaves unset
    (:data:`afep_sumo.scenario.config.BATCH_OUTPUTS`: no fcd, compressed).

    Raises ConfigError (before anything is written) for a scenario that does not fit its
    road, and SimulationError when SUMO or the controller fails. ``configure`` is called with
    the controller before the run starts (a hook for tools, e.g. to capture plans).
    """
    controller_class(controller)  # ValueError for an unknown name, before anything is done
    if seed is not None:
        scenario = scenario.with_seed(seed)
    road = road.with_goal(scenario.planner.goal_angle_deg) if road else load_road_for(scenario)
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
        write_json_atomic(staging / RUN_MARKER, {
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


def _simulate(scenario: Scenario, road: RingRoad, staging: Path, controller_name: str,
              gui: bool, progress: bool, configure: Callable[[Controller], None] | None,
              output: OutputOptions) -> RunRecord:
    sim_cfg = scenario.simulation
    dt = sim_cfg.step_length_s
    n_steps = round(sim_cfg.duration_s / dt)
    ego_controlled = controller_class(controller_name).drives_vehicle
    ego_id = scenario.ego.id
    if ego_controlled:
        # compile or load the IPSO kernel before the clock runs (once per process)
        warm_up(scenario.planner.kernel)
    sim = SumoSimulator(scenario.sim_setup(), road.geometry, staging / "sumo", sim_cfg.seed,
                        ego_controlled=ego_controlled, gui=gui, output=output)
    rng = np.random.default_rng(sim_cfg.seed)
    controller = make_controller(controller_name, scenario.planner, path=road.path, rng=rng,
                                 dt=dt)
    if configure is not None:
        configure(controller)
    observer = Observer(road.path, road.info, road.centreline_offset, dt, ego_id,
                        ego_controlled=ego_controlled)
    show = progress and sys.stderr.isatty()
    report_every = max(1, n_steps // 20)

    def on_step(k: int, sim: Simulator) -> None:
        if k % report_every == 0:
            print(f"\r{scenario.name}: t={sim.time:7.1f}s / {sim_cfg.duration_s:.1f}s",
                  end="", file=sys.stderr, flush=True)

    with sim:
        sim.start()
        loop = run_loop(sim, [AutomatedVehicle(observer, controller)], n_steps,
                        on_step=on_step if show else None)
        if show:
            print(file=sys.stderr)
        command = sim.command_line(relative=True)
    sim.finish_outputs()
    roles = {v.id: v.role for v in scenario.vehicles}
    return RunRecord(
        scenario=scenario, controller=controller_name, road=road.info, path=road.path,
        centreline_offset=road.centreline_offset, ids=loop.ids,
        roles=tuple(roles[i] for i in loop.ids), times=loop.times, snapshots=loop.snapshots,
        sumo_collisions=loop.collisions, log=controller.log, wall_time_s=loop.wall_time_s,
        sumo_dir=staging / "sumo", sumo_command=command, ego_controlled=ego_controlled,
        replay_command=sim.replay_command(),
    )


def _versions() -> dict[str, str]:
    return {
        "afep_sumo": __version__,
        "sumo": sumo_version(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pandas": pandas.__version__,
    }
