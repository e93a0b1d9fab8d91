"""Scenario files: TOML in, typed frozen objects out, strictly checked.

A scenario names the network, lists the vehicles (role, paper lane, polar angle, speed, type),
says how SUMO's human-driven vehicles (HDVs) behave, sets the simulation, and overrides planner
coefficients (defaults live in :class:`afep_sumo.core.params.PlannerParams` only).

Every problem raises :class:`~afep_sumo.errors.ConfigError` naming the file, the key path
(``vehicles.PV.lane``: vehicles by id, as ``--set`` names them) and what is wrong. Unknown keys
are refused with their path and the nearest known key ("did you mean"). A problem with a value
given by ``--set`` is blamed on ``--set``, not on the file. The format reference
(``docs/scenarios.md``, ``afep-sumo schema``) is generated from this module by
:mod:`afep_sumo.scenario.schema`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from afep_sumo.core.params import ParamError, PlannerParams, param_specs
from afep_sumo.errors import ConfigError, stray_key, unknown_key
from afep_sumo.scenario.model import (
    CAR_FOLLOWING_MODELS,
    CAR_FOLLOWING_PARAMS,
    ROLES,
    TOP_LEVEL,
    Scenario,
)
from afep_sumo.scenario.randomize import build_spec, parse_random
from afep_sumo.sim.nets import NETS_DIR, find_network
from afep_sumo.sim.setup import (
    EGO_PLACEMENTS,
    HdvBehaviour,
    OutputOptions,
    Simulation,
    VehicleSpec,
    VehicleType,
)

# ---------------------------------------------------------------------------------------------
# reading


class _Reader:
    """Walks one table of the raw TOML, taking keys off it and checking them."""

    def __init__(self, source: str, path: str, table: Any) -> None:
        self.source = source
        self.path = path
        if not isinstance(table, dict):
            raise ConfigError(source, path, f"must be a table, got {_kind(table)}")
        self.table = dict(table)
        self.known: list[str] = []
        #: Every key the table may hold, when the caller knows them (a required key that is
        #: missing is then reported with a misspelt one the table holds instead).
        self.valid: tuple[str, ...] = ()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, problem: str) -> ConfigError:
        return ConfigError(self.source, self.key(name), problem)

    def missing(self, name: str, extra: str = "") -> ConfigError:
        """The error of a required key the table lacks."""
        stray = stray_key(name, list(self.table), self.valid) if self.valid else None
        hint = f" (is {stray!r} a misspelling of it?)" if stray else ""
        return self.error(name, f"missing{extra}{hint}")

    def number(
        self, name: str, default: float, lo: float = -math.inf, hi: float = math.inf,
        *, integer: bool = False, lo_open: bool = False,
    ) -> Any:
        self.known.append(name)
        if name not in self.table:
            return default
        value = self.table.pop(name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(name, f"must be a number, got {_kind(value)}")
        if integer and not isinstance(value, int):
            raise self.error(name, f"must be an integer, got {value!r}")
        if not math.isfinite(value):
            raise self.error(name, f"must be finite, got {value!r}")
        if value < lo or value > hi or (lo_open and value == lo):
            left = "(" if lo_open else "["
            raise self.error(name, f"must be in {left}{lo:g}, {hi:g}], got {value!r}")
        return int(value) if integer else float(value)

    def string(self, name: str, default: str, choices: tuple[str, ...] | None = None) -> str:
        self.known.append(name)
        if name not in self.table:
            return default
        value = self.table.pop(name)
        if not isinstance(value, str):
            raise self.error(name, f"must be a string, got {_kind(value)}")
        if choices is not None and value not in choices:
            raise self.error(name, f"must be one of {', '.join(choices)}; got {value!r}")
        return value

    def boolean(self, name: str, default: bool) -> bool:
        self.known.append(name)
        if name not in self.table:
            return default
        value = self.table.pop(name)
        if not isinstance(value, bool):
            raise self.error(name, f"must be true or false, got {_kind(value)}")
        return value

    def sub(self, name: str) -> _Reader:
        self.known.append(name)
        return _Reader(self.source, self.key(name), self.table.pop(name, {}))

    def done(self, extra_known: tuple[str, ...] = ()) -> None:
        if self.table:
            name = min(self.table)
            raise self.error(name, unknown_key(name, [*self.known, *extra_known]))


def _kind(value: Any) -> str:
    return {bool: "a boolean", str: "a string", int: "an integer", float: "a number",
            list: "an array", dict: "a table"}.get(type(value), type(value).__name__)


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Read, override (``--set``) and check a scenario file."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(source, "", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(source, "", f"cannot read: {exc}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "", f"not valid TOML: {exc}") from None
    for item in overrides:
        apply_override(raw, item)
    try:
        return parse_scenario(raw, source=source, base_dir=path.resolve().parent,
                              default_name=path.stem)
    except ConfigError as exc:
        raise blame_override(exc, overrides) from None


def blame_override(exc: ConfigError, overrides: list[str] | tuple[str, ...]) -> ConfigError:
    """``exc`` named after the ``--set`` that gave its key its value, when one did (the last
    one of that key wins, as when they are applied), else ``exc`` itself."""
    item = {override_key(item): item for item in overrides}.get(exc.key)
    return exc if item is None else ConfigError("--set", item, exc.problem)


def override_key(item: str) -> str:
    """The key path of one ``section.key=value`` override, as errors name it."""
    return item.split("=", 1)[0].strip()


def apply_override(raw: dict[str, Any], item: str) -> None:
    """Apply one ``section.key=value`` override in place (value parsed as TOML, else a string).

    ``vehicles.<id>.<key>`` addresses a vehicle by its id.
    """
    if "=" not in item:
        raise ConfigError("--set", item, "expected KEY=VALUE, e.g. simulation.duration_s=5")
    key, text = (part.strip() for part in item.split("=", 1))
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise ConfigError("--set", item, "expected section.key=VALUE, e.g. planner.alpha=3")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    node: Any = raw
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            match = [v for v in node if isinstance(v, dict) and v.get("id") == part]
            if not match:
                raise ConfigError("--set", key, f"no vehicle with id {part!r}")
            node = match[0]
            continue
        if not isinstance(node, dict):
            raise ConfigError("--set", key, f"{'.'.join(parts[:i])} is not a table")
        if i == 0 and part not in raw and part not in TOP_LEVEL:
            raise ConfigError("--set", key, unknown_key(part, TOP_LEVEL))
        node = node.setdefault(part, {})
    if not isinstance(node, dict):
        raise ConfigError("--set", key, f"{'.'.join(parts[:-1])} is not a table")
    node[parts[-1]] = value


@dataclass(frozen=True)
class Key:
    """One key of a scenario table: its type, default, range and meaning (the one place that
    both checks a file and documents the format, ``docs/scenarios.md``).

    ``unit`` None: read from the name's suffix (``_m``, ``_mps``, ...;
    :mod:`afep_sumo.scenario.schema`).
    """

    name: str
    kind: str  # "number", "integer", "boolean", "string"
    default: Any
    description: str
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    choices: tuple[str, ...] | None = None
    required: bool = False
    unit: str | None = None


def _keys(*keys: Key) -> dict[str, Key]:
    return {k.name: k for k in keys}


SCENARIO_KEYS = _keys(
    Key("name", "string", "<file name>", "name of the scenario and of its run directory "
        "(no spaces or slashes); default: the file's name without .toml"),
    Key("description", "string", "", "free text"),
    Key("network", "string", "ring", "a network shipped with the package (ring: the paper's "
        "road; ring_wide: Case 3) or a .net.xml path relative to the scenario file"),
)
SIMULATION_KEYS = _keys(
    Key("step_length_s", "number", 0.1, "SUMO's --step-length", 0.001, 1.0),
    Key("duration_s", "number", 60.0, "simulated time", 0.0, 86400.0, lo_open=True),
    Key("seed", "integer", 0, "seed of SUMO (--seed), of the planner's generator and of the "
        "[random] draws; --seed overrides it", 0, 2**31 - 1),
    Key("lateral_resolution_m", "number", 0.5, "SUMO's --lateral-resolution (sublane model; 0 "
        "turns it off)", 0.0, 2.0),
    Key("collision_mingap_factor", "number", 0.0, "SUMO's --collision.mingap-factor (0: "
        "physical contact only)", 0.0, 2.0, unit="-"),
    Key("ego_placement", "string", "lane", "how the controlled ego's pose reaches SUMO each step: "
        "xy = moveToXY (SUMO matches the point to a lane, about 40 us a step); lane = while the "
        "body lies inside one lane, the product computes the advance along it and the lateral "
        "offset on SUMO's own lane shapes (setSpeed, setLateralLanePosition, moveTo on a lane "
        "change; about 3 us) and SUMO moves the ego by that advance in its step; over a line, "
        "moveToXY (SUMO then counts the body in both lanes); its speed reaches SUMO in its "
        "lane's units, as the HDVs' do", choices=EGO_PLACEMENTS),
)
HDV_KEYS = _keys(
    Key("car_following_model", "string", "Krauss", "SUMO's carFollowModel of every HDV",
        choices=CAR_FOLLOWING_MODELS),
    Key("lane_change", "boolean", False, "HDVs change lanes with SUMO's lane-change model "
        "(false: laneChangeMode 0)"),
    Key("keep_initial_speed", "boolean", True, "an HDV's desired speed is its start speed "
        "(unless it has desired_speed_mps); false: its vtype's max_speed_mps"),
)
CAR_FOLLOWING_DEFAULTS: dict[str, float] = {"sigma": 0.0, "tau": 1.0}
CAR_FOLLOWING_KEYS = _keys(*(
    Key(name, "number", CAR_FOLLOWING_DEFAULTS.get(name, "SUMO's"),
        f"SUMO vType attribute {name} of every HDV", lo, hi,
        unit={"tau": "s", "accel": "m/s^2", "decel": "m/s^2", "emergencyDecel": "m/s^2"}
        .get(name, "-"))
    for name, (lo, hi) in CAR_FOLLOWING_PARAMS.items()))
VTYPE_KEYS = _keys(
    Key("length_m", "number", 5.0, "body length (SUMO's length)", 1.0, 30.0),
    Key("width_m", "number", 1.8, "body width", 0.5, 4.0),
    Key("max_speed_mps", "number", 13.89, "ground speed limit of the type (SUMO's maxSpeed; "
        "start speeds are checked against it in SUMO's centreline units, x R_centre/R_lane)",
        0.1, 70.0),
    Key("min_gap_m", "number", 2.5, "SUMO's minGap (standstill gap to the leader)", 0.0, 20.0),
)
VEHICLE_KEYS = _keys(
    Key("id", "string", None, "unique name (no spaces, dots or brackets); --set and messages "
        "address the vehicle as vehicles.ID", required=True),
    Key("role", "string", None, "ego (the automated SV, exactly one), PV, IV, RV (the paper's "
        "neighbours, for plots) or HDV", choices=ROLES, required=True),
    Key("lane", "integer", None, "the paper's lane number: SUMO lane index + 1 (1 = outer "
        "lane)", 1, 16, required=True),
    Key("angle_deg", "number", None, "polar angle of the vehicle's centre about the ring's "
        "centre, from the ray to Exit 2, positive in the driving direction", -360.0, 360.0,
        required=True),
    Key("speed_mps", "number", None, "start speed (ground speed); at most the vtype's "
        "max_speed_mps in SUMO's centreline units", 0.0, 70.0, required=True),
    Key("vtype", "string", "passenger", "a vehicle type: passenger or one of [vtypes]"),
    Key("desired_speed_mps", "number", 0.0, "HDVs: speed kept when unobstructed; 0: the "
        "[hdv].keep_initial_speed rule", 0.0, 70.0),
)
OUTPUT_KEYS = _keys(
    Key("trace", "boolean", "run: true; batch: false", "write trace.csv (one row per vehicle "
        "per step; about 0.9 MB a random_traffic run even gzipped). A batch run without it "
        "is re-created byte for byte by afep-sumo run --seed N, and replayed by SUMO from sumo/"),
    Key("fcd", "boolean", "run: false; batch: false", "SUMO's fcd output sumo/fcd.xml (every "
        "vehicle every step; it repeats the trace and costs SUMO about 19 us a step, so it is "
        "off unless asked for: fcd = true, or --outputs all)"),
    Key("ssm", "boolean", "run: true; batch: true", "SUMO's SSM device on the ego "
        "(sumo/ssm.xml: TTC, DRAC, PET conflicts; min_ttc_ssm_s of summary.csv)"),
    Key("compress", "boolean", "run: false; batch: true", "gzip the trace (trace.csv.gz) and "
        "SUMO's outputs (.xml.gz); pandas and SUMO read both directly"),
)


def _take(r: _Reader, key: Key, default: Any = None, *, hi: float | None = None) -> Any:
    """Read ``key`` from ``r`` with its type and range (``default``/``hi`` override)."""
    default = key.default if default is None else default
    if key.required and key.name not in r.table:
        raise r.missing(key.name, f" (one of {', '.join(key.choices)})" if key.choices else "")
    if key.kind in ("number", "integer"):
        return r.number(key.name, default, key.lo, key.hi if hi is None else hi,
                        integer=key.kind == "integer", lo_open=key.lo_open)
    if key.kind == "boolean":
        return r.boolean(key.name, default)
    return r.string(key.name, default, key.choices)


OUTPUT_WORDS = ("trace", "fcd", "ssm", "gz")


def parse_outputs(text: str) -> OutputOptions:
    """``--outputs``: comma-separated words of :data:`OUTPUT_WORDS` (what to write; ``gz``
    compresses), ``none`` (summary, events and run.json only) or ``all``."""
    words = [w.strip() for w in text.split(",") if w.strip()]
    if words == ["none"]:
        return OutputOptions(trace=False, fcd=False, ssm=False, compress=False)
    if "all" in words:
        words = [w for w in words if w != "all"] + ["trace", "fcd", "ssm"]
    bad = [w for w in words if w not in OUTPUT_WORDS]
    if bad or not words:
        raise ConfigError("--outputs", text, f"expected a comma-separated list of "
                          f"{', '.join(OUTPUT_WORDS)} (or all, none), e.g. trace,ssm,gz")
    return OutputOptions(trace="trace" in words, fcd="fcd" in words, ssm="ssm" in words,
                         compress="gz" in words)


def parse_scenario(
    raw: dict[str, Any], *, source: str, base_dir: Path, default_name: str = "scenario"
) -> Scenario:
    """A checked :class:`Scenario` from a scenario file's tables (ConfigError otherwise);
    the tables are read in the order of the file format."""
    top = _Reader(source, "", raw)
    name, description, network_name, network = _parse_meta(top.sub("scenario"), default_name,
                                                           base_dir)
    simulation = _parse_simulation(top.sub("simulation"))
    hdv = _parse_hdv(top.sub("hdv"))
    vtypes = _parse_vtypes(top.sub("vtypes"))
    vehicles = _parse_vehicles(top, vtypes)
    planner = _parse_planner(top.sub("planner"))
    outr = top.sub("output")
    output = OutputOptions(**{k: outr.boolean(k, None) for k in OUTPUT_KEYS})  # type: ignore[arg-type]
    outr.done()
    random = parse_random(top.table.pop("random", {}), source=source,
                          vehicles=vehicles, vtypes=vtypes)
    top.known.append("random")
    top.done()
    return Scenario(
        name=name, source=source, network=network, network_name=network_name,
        description=description, simulation=simulation, hdv=hdv, vtypes=vtypes,
        vehicles=vehicles, planner=planner, random=random, output=output,
    )


def _parse_meta(meta: _Reader, default_name: str,
                base_dir: Path) -> tuple[str, str, str, Path]:
    """``[scenario]``: (name, description, network name, network file)."""
    name = _take(meta, SCENARIO_KEYS["name"], default_name)
    if not name or any(c in name for c in "/\\ "):
        raise meta.error("name",
                         f"must be a non-empty name without spaces or slashes, got {name!r}")
    description = _take(meta, SCENARIO_KEYS["description"])
    network_name = _take(meta, SCENARIO_KEYS["network"])
    network = find_network(network_name, base_dir)
    if network is None:
        raise meta.error("network", f"no network {network_name!r} (looked in {NETS_DIR} and "
                                    f"relative to the scenario file)")
    meta.done()
    return name, description, network_name, network



def _parse_simulation(simr: _Reader) -> Simulation:
    """``[simulation]``: at least 2 steps (the reports need 3 samples)."""
    simulation = Simulation(**{k: _take(simr, key) for k, key in SIMULATION_KEYS.items()})
    if simulation.duration_s < 2.0 * simulation.step_length_s:
        raise simr.error("duration_s", f"must be at least 2 steps of step_length_s "
                                       f"({2.0 * simulation.step_length_s:g} s), "
                                       f"got {simulation.duration_s:g}")
    simr.done()
    return simulation

def _parse_hdv(hdvr: _Reader) -> HdvBehaviour:
    """``[hdv]`` and ``[hdv.car_following]``."""
    model = _take(hdvr, HDV_KEYS["car_following_model"])
    cfr = hdvr.sub("car_following")
    car_following = []
    for key in sorted(set(cfr.table) | set(CAR_FOLLOWING_DEFAULTS)):
        if key not in CAR_FOLLOWING_KEYS:
            close = unknown_key(key, list(CAR_FOLLOWING_KEYS))
            raise cfr.error(key, f"{close} (car-following parameters: "
                                 f"{', '.join(CAR_FOLLOWING_PARAMS)})")
        car_following.append((key, _take(cfr, CAR_FOLLOWING_KEYS[key],
                                         CAR_FOLLOWING_DEFAULTS.get(key, 0.0))))
    cfr.done()
    hdv = HdvBehaviour(
        car_following_model=model,
        car_following=tuple(car_following),
        lane_change=_take(hdvr, HDV_KEYS["lane_change"]),
        keep_initial_speed=_take(hdvr, HDV_KEYS["keep_initial_speed"]),
    )
    hdvr.done()
    return hdv


def _parse_vtypes(vtr: _Reader) -> dict[str, VehicleType]:
    """``[vtypes.<name>]``, over the built-in ``passenger``."""
    vtypes = {"passenger": VehicleType("passenger")}
    for tname in list(vtr.table):
        r = vtr.sub(tname)
        base = vtypes.get(tname, VehicleType(tname))
        vtypes[tname] = VehicleType(name=tname, **{
            k: _take(r, key, getattr(base, k)) for k, key in VTYPE_KEYS.items()})
        r.done()
    vtr.done()
    return vtypes


def _parse_vehicles(top: _Reader, vtypes: dict[str, VehicleType]) -> tuple[VehicleSpec, ...]:
    """``[[vehicles]]``: ids unique, exactly one ego, types known, speeds within the type's."""
    source = top.source
    raw_vehicles = top.table.pop("vehicles", [])
    top.known.append("vehicles")
    if not isinstance(raw_vehicles, list):
        raise ConfigError(source, "vehicles",
                          f"must be an array of tables, got {_kind(raw_vehicles)}")
    vehicles = []
    seen_ids: set[str] = set()
    for i, item in enumerate(raw_vehicles):
        r = _Reader(source, f"vehicles[{i}]", item)
        r.valid = tuple(VEHICLE_KEYS)
        vid = _take(r, VEHICLE_KEYS["id"])
        if not vid or any(c.isspace() or c in ".[]" for c in vid):
            raise r.error("id", f"must be a non-empty name without spaces, dots or brackets, "
                                f"got {vid!r}")
        if vid in seen_ids:
            raise r.error("id", f"duplicate id {vid!r}")
        seen_ids.add(vid)
        r.path = f"vehicles.{vid}"
        vehicles.append(_parse_vehicle(r, vid, vtypes))
        r.done()
    n_ego = sum(v.role == "ego" for v in vehicles)
    if n_ego != 1:
        # a misspelt [[vehicles]] (the ego's, say) is named, not only "found 0"
        stray = stray_key("vehicles", list(top.table), TOP_LEVEL)
        if stray is not None:
            raise ConfigError(source, stray, unknown_key(stray, TOP_LEVEL))
        raise ConfigError(source, "vehicles",
                          f"needs exactly one vehicle with role 'ego', found {n_ego}")
    return tuple(vehicles)


def _parse_vehicle(r: _Reader, vid: str, vtypes: dict[str, VehicleType]) -> VehicleSpec:
    role = _take(r, VEHICLE_KEYS["role"])
    for required in ("lane", "angle_deg", "speed_mps"):
        if required not in r.table:
            raise r.missing(required)
    vtype = _take(r, VEHICLE_KEYS["vtype"])
    if vtype not in vtypes:
        raise r.error("vtype",
                      f"no vehicle type {vtype!r} (known: {', '.join(sorted(vtypes))})")
    vmax = vtypes[vtype].max_speed_mps
    return VehicleSpec(
        id=vid,
        role=role,
        lane=_take(r, VEHICLE_KEYS["lane"]),
        angle_deg=_take(r, VEHICLE_KEYS["angle_deg"]),
        speed_mps=_take(r, VEHICLE_KEYS["speed_mps"], hi=vmax),
        vtype=vtype,
        desired_speed_mps=_take(r, VEHICLE_KEYS["desired_speed_mps"], hi=vmax),
    )


def _parse_planner(r: _Reader) -> PlannerParams:
    """``[planner]``: each key read against its declaration in :mod:`afep_sumo.core.params`
    (type here, range and the relations between keys by :func:`check_params`)."""
    defaults = PlannerParams()
    values: dict[str, Any] = {}
    for name, spec in param_specs().items():
        default = getattr(defaults, name)
        if spec.choices is not None:
            values[name] = r.string(name, default, spec.choices)
        else:
            values[name] = r.number(name, default, spec.lo, spec.hi,
                                    integer=isinstance(default, int), lo_open=spec.lo_open)
    r.done()
    try:
        return PlannerParams(**values)
    except ParamError as exc:
        raise r.error(exc.name, exc.problem) from None


def check_against_road(scenario: Scenario, lane_radii: tuple[float, ...],
                       overrides: list[str] | tuple[str, ...] = ()) -> None:
    """Checks that need the road: lanes that exist, vehicles that do not overlap at the start.

    ``lane_radii[k]`` is the centre radius [m] of SUMO lane index k. A problem with a value
    that one of ``overrides`` (``--set``) gave is named after that override.
    """
    try:
        _check_against_road(scenario, lane_radii)
    except ConfigError as exc:
        raise blame_override(exc, overrides) from None


def _check_against_road(scenario: Scenario, lane_radii: tuple[float, ...]) -> None:
    source = scenario.source
    n_lanes = len(lane_radii)
    for v in scenario.vehicles:
        if not 1 <= v.lane <= n_lanes:
            raise ConfigError(source, f"vehicles.{v.id}.lane",
                              f"lane {v.lane} does not exist (the network has lanes 1-{n_lanes})")
    for v in scenario.vehicles:
        # SUMO gets speeds in centreline units (lane positions are along the edge centreline):
        # x R_centre / R_lane, 1.023 on the paper's inner lane; above the vType's maxSpeed it
        # refuses the departure ("Departure speed ... too high") and the run dies
        vt = scenario.vtypes[v.vtype]
        units = centreline_units(lane_radii, v.lane_index)
        for key in ("speed_mps", "desired_speed_mps"):
            ground = getattr(v, key)
            if ground * units > vt.max_speed_mps * (1 + 1e-9):
                raise ConfigError(
                    source, f"vehicles.{v.id}.{key}",
                    f"{ground:g} m/s in lane {v.lane} is {ground * units:.3f} m/s in SUMO's "
                    f"centreline units, above vtype {vt.name!r}'s max_speed_mps "
                    f"{vt.max_speed_mps:g}; at most {vt.max_speed_mps / units:.3f} m/s there")
    if scenario.random:
        _check_random_speeds(scenario, lane_radii)
    for i, a in enumerate(scenario.vehicles):
        for j in range(i):
            b = scenario.vehicles[j]
            if a.lane != b.lane:
                continue
            gap_deg = abs((a.angle_deg - b.angle_deg + 180.0) % 360.0 - 180.0)
            centre_distance = math.radians(gap_deg) * lane_radii[a.lane_index]
            need = 0.5 * (scenario.vtypes[a.vtype].length_m + scenario.vtypes[b.vtype].length_m)
            if centre_distance < need:
                raise ConfigError(
                    source, f"vehicles.{a.id}.angle_deg",
                    f"{a.id} overlaps {b.id} at the start (centres {centre_distance:.2f} m apart "
                    f"in lane {a.lane}, need at least {need:.2f} m)")


def _check_random_speeds(scenario: Scenario, lane_radii: tuple[float, ...]) -> None:
    """A ``[random]`` speed that SUMO would refuse on some lane is bad input at load time
    (else a batch would record the seeds that draw it as failed): speeds are checked in SUMO's
    centreline units on the lane where they are largest."""

    spec = build_spec(scenario.random, source=scenario.source, vehicles=scenario.vehicles,
                      vtypes=scenario.vtypes)
    units = max(centreline_units(lane_radii, k) for k in range(len(lane_radii)))
    checks = []
    if spec.hdv is not None:
        vmax = min(scenario.vtypes[str(n)].max_speed_mps for n in spec.hdv.vtype.args)
        checks.append(("random.hdv.speed_mps", spec.hdv.speed, vmax))
        if spec.hdv.desired is not None:
            checks.append(("random.hdv.desired_speed_mps", spec.hdv.desired, vmax))
    listed = {v.id: v for v in scenario.vehicles}
    for vid, dists in spec.vehicles:
        vmax = scenario.vtypes[listed[vid].vtype].max_speed_mps
        checks += [(f"random.vehicles.{vid}.{name}", dist, vmax) for name, dist in dists
                   if name in ("speed_mps", "desired_speed_mps")]
    for key, dist, vmax in checks:
        hi = dist.support()[1]
        if hi * units > vmax * (1 + 1e-9):
            raise ConfigError(
                scenario.source, key,
                f"can draw {hi:g} m/s, which is {hi * units:.3f} m/s in SUMO's centreline "
                f"units on the inner lane, above the vtype's max_speed_mps {vmax:g}; draw at "
                f"most {vmax / units:.3f} m/s")


def centreline_units(lane_radii: tuple[float, ...], lane_index: int) -> float:
    """SUMO speed per ground speed on lane ``lane_index`` of a ring: lane positions and speeds
    are in units of the edge centreline (the middle of the road), R_centre / R_lane."""
    return 0.5 * (lane_radii[0] + lane_radii[-1]) / lane_radii[lane_index]
