"""A scenario as the product holds it: frozen records, fully checked, and written back as TOML.

:mod:`afep_sumo.scenario.config` reads scenario files into a :class:`Scenario`;
:mod:`afep_sumo.scenario.randomize` samples a concrete one from its ``[random]`` table. The
records of what SUMO is given (vehicles, types, HDV behaviour, simulation, outputs) are the
simulator layer's (:mod:`afep_sumo.sim.setup`); a scenario hands them down as a
:class:`~afep_sumo.sim.setup.SimSetup`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from afep_sumo.core.params import PlannerParams
from afep_sumo.sim.setup import (
    HdvBehaviour,
    OutputOptions,
    SimSetup,
    Simulation,
    VehicleSpec,
    VehicleType,
)

ROLES = ("ego", "PV", "IV", "RV", "HDV")
#: The tables of a scenario file.
TOP_LEVEL = ("scenario", "simulation", "hdv", "vtypes", "vehicles", "planner", "output",
             "random")
CAR_FOLLOWING_MODELS = ("Krauss", "KraussOrig1", "KraussPS", "IDM", "EIDM", "ACC")
#: SUMO vType attributes accepted under ``[hdv.car_following]``, with their allowed range.
CAR_FOLLOWING_PARAMS: dict[str, tuple[float, float]] = {
    "sigma": (0.0, 1.0),
    "tau": (0.01, 10.0),
    "accel": (0.01, 20.0),
    "decel": (0.01, 20.0),
    "emergencyDecel": (0.01, 30.0),
    "delta": (0.1, 10.0),
    "stepping": (1.0, 100.0),
    "speedDev": (0.0, 1.0),
    "lcStrategic": (0.0, 100.0),
    "lcCooperative": (0.0, 1.0),
    "lcSpeedGain": (0.0, 100.0),
    "lcKeepRight": (0.0, 100.0),
    "lcAssertive": (0.0, 100.0),
}


@dataclass(frozen=True)
class Scenario:
    """A fully checked scenario. ``source`` is the file it came from (for messages)."""

    name: str
    source: str
    network: Path
    network_name: str
    description: str
    simulation: Simulation
    hdv: HdvBehaviour
    vtypes: dict[str, VehicleType]
    vehicles: tuple[VehicleSpec, ...]
    planner: PlannerParams
    random: dict[str, Any] = field(default_factory=dict)
    output: OutputOptions = field(default_factory=lambda: OutputOptions())

    @property
    def ego(self) -> VehicleSpec:
        return next(v for v in self.vehicles if v.role == "ego")

    def vtype_of(self, vehicle: VehicleSpec) -> VehicleType:
        return self.vtypes[vehicle.vtype]

    def with_seed(self, seed: int) -> Scenario:
        return replace(self, simulation=replace(self.simulation, seed=seed))

    def to_toml(self) -> str:
        return dump_toml(scenario_to_dict(self))

    def digest(self) -> str:
        """sha256 of the effective scenario (its TOML dump without ``[output]``, which changes
        which files are written, not what they say): the scenario hash of reports."""
        data = scenario_to_dict(self)
        data.pop("output", None)
        return hashlib.sha256(dump_toml(data).encode()).hexdigest()

    def with_output(self, output: OutputOptions) -> Scenario:
        return replace(self, output=self.output.merged(output))

    def sim_setup(self) -> SimSetup:
        """What the simulator is given of this scenario."""
        return SimSetup(network=self.network, simulation=self.simulation, hdv=self.hdv,
                        vtypes=self.vtypes, vehicles=self.vehicles,
                        ego_max_speed_mps=self.planner.max_speed_mps,
                        ego_desired_speed_mps=self.planner.desired_speed_mps)


# ---------------------------------------------------------------------------------------------
# writing


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    out: dict[str, Any] = {
        "scenario": {"name": s.name, "description": s.description, "network": s.network_name},
        "simulation": {f.name: getattr(s.simulation, f.name) for f in fields(Simulation)},
        "hdv": {
            "car_following_model": s.hdv.car_following_model,
            "lane_change": s.hdv.lane_change,
            "keep_initial_speed": s.hdv.keep_initial_speed,
            "car_following": dict(s.hdv.car_following),
        },
        "vtypes": {n: {f.name: getattr(t, f.name) for f in fields(VehicleType) if f.name != "name"}
                   for n, t in sorted(s.vtypes.items())},
        "planner": {f.name: getattr(s.planner, f.name) for f in fields(PlannerParams)},
        "vehicles": [{f.name: getattr(v, f.name) for f in fields(VehicleSpec)} for v in s.vehicles],
    }
    output = {f.name: getattr(s.output, f.name) for f in fields(OutputOptions)
              if getattr(s.output, f.name) is not None}
    if output:
        out["output"] = output
    if s.random:
        out["random"] = s.random
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + items + " }"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def _toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else _toml_value(key)


def dump_toml(data: dict[str, Any]) -> str:
    """Write nested dicts (tables) and lists of dicts (arrays of tables) as TOML."""
    lines: list[str] = []

    def table(prefix: str, body: dict[str, Any]) -> None:
        scalars = {k: v for k, v in body.items()
                   if not isinstance(v, dict) and not _is_table_array(v)}
        if prefix and (scalars or not body):
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        if scalars:
            lines.append("")
        for k, v in body.items():
            name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
            if isinstance(v, dict):
                table(name, v)
            elif _is_table_array(v):
                for item in v:
                    lines.append(f"[[{name}]]")
                    for ik, iv in item.items():
                        lines.append(f"{_toml_key(ik)} = {_toml_value(iv)}")
                    lines.append("")

    table("", data)
    return "\n".join(lines).rstrip() + "\n"


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)
