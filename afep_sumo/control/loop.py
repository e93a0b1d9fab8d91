"""The closed loop, as a seam: observe all, decide and apply, step, on any :class:`Simulator`.

:func:`run_loop` takes a started simulator and one :class:`AutomatedVehicle` (an observer and a
controller) per automated vehicle; it knows nothing of SUMO, scenario files or reports. The run
(:mod:`afep_sumo.app.runner`) hands it the real SUMO; tests hand it a fake
(``tests/fake_sim.py``) and drive the very same loop.

Each step every automated vehicle's scene is built from the same snapshot before any of them
acts (the two-phase loop: everyone decides on one state of the world, then it advances). The
loop records a compact snapshot of every vehicle each step (a preallocated array); everything
derived for the reports is computed after the loop, vectorised over the run.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from afep_sumo.control.controller import Controller
from afep_sumo.control.observer import Observer
from afep_sumo.core.scene import Scene
from afep_sumo.errors import SimulationError
from afep_sumo.sim.adapter import Collision, Simulator


@dataclass(frozen=True)
class AutomatedVehicle:
    """One automated vehicle of a run: the observer building its scene and its controller."""

    observer: Observer
    controller: Controller


@dataclass(frozen=True)
class LoopRecord:
    """What the loop saw.

    ``snapshots[k]`` is :meth:`Simulator.snapshot` at ``times[k]`` (shape (n_steps + 1,
    n_vehicles, 6), vehicles in the order of ``ids``); ``wall_time_s`` is the wall-clock time of
    the stepping alone [s].
    """

    ids: tuple[str, ...]
    times: NDArray[np.float64]
    snapshots: NDArray[np.float64]
    collisions: list[Collision]
    wall_time_s: float


def run_loop(sim: Simulator, vehicles: Sequence[AutomatedVehicle], n_steps: int, *,
             on_step: Callable[[int, Simulator], None] | None = None) -> LoopRecord:
    """Run ``n_steps`` steps of a started simulator with the given automated vehicles.

    ``on_step(k, sim)`` is called after step k (progress reports). An exception of a
    controller or of the simulator becomes a :class:`SimulationError` naming the time.
    """
    ids = sim.vehicle_ids()
    snapshots = np.full((n_steps + 1, len(ids), 6), np.nan)
    times = np.zeros(n_steps + 1)
    collisions: list[Collision] = []
    scenes = [v.observer.scene(sim) for v in vehicles]
    for v, scene in zip(vehicles, scenes, strict=True):
        v.controller.setup(sim, scene)
    wall0 = time.perf_counter()
    try:
        for k in range(n_steps):
            times[k] = sim.time
            snapshots[k] = sim.snapshot()
            if k:
                scenes = [_observe(v, sim, snapshots[k]) for v in vehicles]
            for v, scene in zip(vehicles, scenes, strict=True):
                v.controller.step(scene, sim)
            collisions.extend(sim.step())
            if on_step is not None:
                on_step(k, sim)
        times[n_steps] = sim.time
        snapshots[n_steps] = sim.snapshot()
    except SimulationError:
        raise
    except Exception as exc:  # SUMO's own exceptions and controller bugs alike
        raise SimulationError(f"run failed at t={sim.time:.1f}s: "
                              f"{type(exc).__name__}: {exc}") from exc
    return LoopRecord(ids=ids, times=times, snapshots=snapshots, collisions=collisions,
                      wall_time_s=time.perf_counter() - wall0)


def _observe(vehicle: AutomatedVehicle, sim: Simulator, snapshot: NDArray[np.float64]) -> Scene:
    t_obs = time.perf_counter()
    scene = vehicle.observer.scene(sim, snapshot)
    vehicle.controller.log.observe_times_s.append(time.perf_counter() - t_obs)
    return scene
