"""SumoSimulator.snapshot's heading filter against the array-only reference it replaced.

The filter finds the steps that hold nothing on plain floats; the reference below is the
former implementation, every step on numpy arrays. Both run on scripted SUMO getters (no
SUMO): random turns, one-step spikes, persistent jumps, back-to-back spikes, the controlled
ego's jumps (never held), across the +-180 deg seam; every snapshot must be the same array,
bit for bit (planted, each caught: the controlled ego held too, a vehicle held two steps
running, the stored turn taken unclipped, the plain-float check at twice the threshold, the
held mask of the step before kept after a step that held nothing)."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest

from afep_sumo.sim import sumo
from afep_sumo.sim.sumo import HEADING_JUMP_RAD, SumoSimulator


class _Reference:
    """The former array-only heading filter of SumoSimulator.snapshot."""

    def __init__(self, half: np.ndarray, sumo_driven: np.ndarray) -> None:
        self.half, self.sumo_driven = half, sumo_driven
        self.prev_raw: np.ndarray | None = None
        self.prev_heading = self.prev_turn = np.zeros(0)
        self.held = np.zeros(0, dtype=bool)
        self.prev_jump: np.ndarray | None = None

    def last_turn(self) -> np.ndarray:
        if self.prev_jump is not None:
            return sumo._clipped_turn(self.prev_jump)
        return self.prev_turn

    def snapshot(self, table: list[tuple[float, ...]]) -> np.ndarray:
        rows = np.array(table, dtype=float).reshape(len(table), 6)
        heading = np.radians(90.0 - rows[:, 2])
        raw = heading
        if self.prev_raw is not None and self.prev_raw.shape == raw.shape:
            jump = (raw - self.prev_raw + math.pi) % (2.0 * math.pi) - math.pi
            over = np.abs(jump) > HEADING_JUMP_RAD
            spike = over & self.sumo_driven & ~self.held if over.any() else over
            if spike.any():
                last_turn = self.last_turn()
                heading = np.where(spike, self.prev_heading + last_turn, raw)
                self.prev_turn = np.where(spike, last_turn, sumo._clipped_turn(jump))
                self.prev_jump = None
            else:
                self.prev_jump = jump
            self.held = spike
        else:
            self.prev_turn = np.zeros_like(heading)
            self.prev_jump = None
            self.held = np.zeros(heading.shape, dtype=bool)
        self.prev_raw = raw
        self.prev_heading = heading
        rows[:, 0] -= self.half * np.cos(heading)
        rows[:, 1] -= self.half * np.sin(heading)
        rows[:, 2] = heading
        return rows


def _angles(rng: np.random.Generator, n_steps: int, n_veh: int) -> np.ndarray:
    """SUMO angles [deg] per step and vehicle: smooth turns with spikes and lasting jumps."""
    a = np.cumsum(rng.normal(0.0, 1.5, (n_steps, n_veh)), axis=0) + rng.uniform(0, 360, n_veh)
    for _ in range(n_steps // 4):
        k, i = int(rng.integers(1, n_steps)), int(rng.integers(n_veh))
        kind = rng.integers(3)
        if kind == 0:  # a one-step spike
            a[k, i] += rng.choice([-1.0, 1.0]) * rng.uniform(5.0, 40.0)
        elif kind == 1:  # a jump that lasts
            a[k:, i] += rng.choice([-1.0, 1.0]) * rng.uniform(5.0, 30.0)
        else:  # two spikes in a row
            a[k:k + 2, i] += rng.uniform(6.0, 20.0)
    # just above and just below the threshold, and across SUMO's 0/360 seam
    a[5, 0] = a[4, 0] + math.degrees(HEADING_JUMP_RAD) * (1.0 + 1e-12)
    a[7, 0] = a[6, 0] + math.degrees(HEADING_JUMP_RAD) * (1.0 - 1e-12)
    return np.mod(a, 360.0)


@pytest.mark.parametrize("seed", range(6))
def test_the_heading_filter_is_the_array_reference_bit_for_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_veh, n_steps = int(rng.integers(1, 9)), 300
    ids = tuple(f"v{i}" for i in range(n_veh))
    angles = _angles(rng, n_steps, n_veh)
    xy = rng.uniform(-70.0, 70.0, (n_steps, n_veh, 2))
    other = rng.uniform(-3.0, 10.0, (n_steps, n_veh, 2))
    step = {"k": 0}

    def col(values: np.ndarray):
        return lambda vid: float(values[step["k"], ids.index(vid)])

    vehicle = types.SimpleNamespace(
        getPosition=lambda vid: tuple(xy[step["k"], ids.index(vid)].tolist()),
        getAngle=col(angles), getSpeed=col(other[:, :, 0]), getAcceleration=col(other[:, :, 1]),
        getLaneIndex=lambda vid: ids.index(vid) % 2)
    sim = SumoSimulator(*_setup_args(), ego_controlled=True)
    sim._traci = types.SimpleNamespace(vehicle=vehicle)  # type: ignore[assignment]
    sim._ids = ids
    sim._half_lengths = rng.uniform(1.0, 3.0, n_veh)
    sim._sumo_driven = np.arange(n_veh) != 0  # vehicle 0 is the controlled ego
    ref = _Reference(sim._half_lengths, sim._sumo_driven)
    held_any = False
    for k in range(n_steps):
        step["k"] = k
        table = [(*vehicle.getPosition(v), vehicle.getAngle(v), vehicle.getSpeed(v),
                  vehicle.getAcceleration(v), vehicle.getLaneIndex(v)) for v in ids]
        got, want = sim.snapshot(), ref.snapshot(table)
        assert got.dtype == want.dtype and np.array_equal(got, want), f"step {k}"
        held_any |= bool(ref.held.any())
    assert held_any  # the scripted spikes were held somewhere
    sim._traci = None


def _setup_args():
    """A SumoSimulator's constructor arguments (nothing is started)."""
    from pathlib import Path

    from afep_sumo.app.runner import load_road_for
    from afep_sumo.scenario.config import load_scenario

    repo = Path(__file__).resolve().parents[2]
    scenario = load_scenario(repo / "scenarios" / "case1.toml")
    road = load_road_for(scenario)
    return scenario.sim_setup(), road.geometry, Path("/nonexistent"), 0
