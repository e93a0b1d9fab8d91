"""What SUMO is given for one run: a plain record of the vehicles, their types, the HDVs'
behaviour, the simulation settings and the outputs (no scenario file, no planner).

:class:`afep_sumo.scenario.model.Scenario` builds a :class:`SimSetup` (``Scenario.sim_setup``);
the simulator layer sees nothing above it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

from afep_sumo.core.lanes import paper_lane_to_index


@dataclass(frozen=True)
class VehicleType:
    """A vehicle type: footprint and SUMO limits."""

    name: str
    length_m: float = 5.0
    width_m: float = 1.8
    max_speed_mps: float = 13.89
    min_gap_m: float = 2.5


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle at the start: the paper's tuple (lane, angle, speed) plus role and type.

    ``lane`` is the paper's lane number (SUMO lane index + 1). ``angle_deg`` is the polar angle
    of the vehicle's centre about the ring's centre, from the ray to Exit 2, positive in the
    driving direction. ``desired_speed_mps`` (HDVs) is the speed it keeps when unobstructed;
    0 means "its start speed" when ``[hdv].keep_initial_speed`` is true.
    """

    id: str
    role: str
    lane: int
    angle_deg: float
    speed_mps: float
    vtype: str = "passenger"
    desired_speed_mps: float = 0.0

    @property
    def lane_index(self) -> int:
        return paper_lane_to_index(self.lane)


@dataclass(frozen=True)
class HdvBehaviour:
    """How SUMO drives the human-driven vehicles."""

    car_following_model: str = "Krauss"
    car_following: tuple[tuple[str, float], ...] = (("sigma", 0.0), ("tau", 1.0))
    lane_change: bool = False
    keep_initial_speed: bool = True


#: How the controlled ego's pose reaches SUMO (``Simulation.ego_placement``): ``xy`` by
#: ``moveToXY``, ``lane`` by its lane, advance and lateral offset while its body lies inside
#: one lane and by ``moveToXY`` over a line (:class:`SumoSimulator`).
EGO_PLACEMENTS = ("xy", "lane")


@dataclass(frozen=True)
class Simulation:
    step_length_s: float = 0.1
    duration_s: float = 60.0
    seed: int = 0
    lateral_resolution_m: float = 0.5
    collision_mingap_factor: float = 0.0
    ego_placement: str = "lane"


@dataclass(frozen=True)
class OutputOptions:
    """Which files a run writes (``[output]``, ``--outputs``); None: the command's default."""

    trace: bool | None = None
    fcd: bool | None = None
    ssm: bool | None = None
    compress: bool | None = None

    def resolved(self, *, batch: bool) -> OutputOptions:
        defaults = BATCH_OUTPUTS if batch else RUN_OUTPUTS
        return OutputOptions(**{f.name: getattr(defaults, f.name) if getattr(self, f.name) is None
                                else getattr(self, f.name) for f in fields(OutputOptions)})

    def merged(self, other: OutputOptions) -> OutputOptions:
        """``other``'s values where set, else these."""
        return OutputOptions(**{f.name: getattr(other, f.name) if getattr(other, f.name)
                                is not None else getattr(self, f.name)
                                for f in fields(OutputOptions)})


#: Defaults of ``afep-sumo run`` and ``afep-sumo batch`` (docs/scenarios.md, [output]). SUMO's
#: fcd output is off in both: it repeats the trace and costs SUMO about 19 us a step.
RUN_OUTPUTS = OutputOptions(trace=True, fcd=False, ssm=True, compress=False)
BATCH_OUTPUTS = OutputOptions(trace=False, fcd=False, ssm=True, compress=True)


@dataclass(frozen=True)
class SimSetup:
    """Everything the simulator needs of a run, as plain values.

    ``ego_max_speed_mps`` is the ego's maximum speed when the product drives it (the planner's
    maximum); ``ego_desired_speed_mps`` the speed SUMO's own model drives the baseline ego at.
    """

    network: Path
    simulation: Simulation
    hdv: HdvBehaviour
    vtypes: dict[str, VehicleType]
    vehicles: tuple[VehicleSpec, ...]
    ego_max_speed_mps: float
    ego_desired_speed_mps: float

    @property
    def ego(self) -> VehicleSpec:
        return next(v for v in self.vehicles if v.role == "ego")

    def vtype_of(self, vehicle: VehicleSpec) -> VehicleType:
        return self.vtypes[vehicle.vtype]
