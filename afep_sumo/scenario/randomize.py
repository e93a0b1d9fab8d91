"""Randomised scenarios: a ``[random]`` table of distributions, sampled from the run's seed.

A scenario file may give distributions instead of numbers for the things a Monte Carlo study
varies: extra HDVs (how many, in which lanes, where, how fast, of which type), the start state of
listed vehicles, and SUMO's car-following parameters. :func:`parse_random` checks the table when
the scenario is loaded (so a bad table is refused with the file, the key and the problem);
:func:`sample_scenario` turns a scenario and a seed into a plain concrete :class:`Scenario`
(``random`` empty), which is what a batch runs and hashes. No paper equation is implemented here.

Syntax (every value below may also be a plain number, meaning "always this")::

    { uniform = [a, b] }                     a <= x <= b
    { normal = [mu, sd], clip = [lo, hi] }   clipped to [lo, hi] (clip required on bounded keys)
    { choice = [v1, v2, ...], weights = [w1, w2, ...] }   weights optional (equal)
    { integer = [a, b] }                     an integer a <= k <= b (both ends included)
    { spread = jitter_deg }                  ``random.hdv.angle_deg`` only: see below

Sections::

    [random.hdv]                 HDVs generated in addition to the listed vehicles
    count = { integer = [10, 20] }       required
    lane = { choice = [1, 2] }           paper lane of each; default: every lane of the network
    angle_deg = { spread = 3.0 }         default; or any distribution (independent angles)
    speed_mps = { uniform = [3, 8] }     required
    desired_speed_mps = ...              optional; default 0 = the [hdv].keep_initial_speed rule
    vtype = { choice = ["passenger", "van"] }   optional; default "passenger"
    replace_listed = false               true: the file's role-"HDV" vehicles are dropped
    min_clearance_m = 1.0                bumper-to-bumper clearance at the start [m]
    id_prefix = "rhdv"                   ids are rhdv000, rhdv001, ...

    [random.car_following]       one draw per run, applied to every HDV (one SUMO vType)
    sigma = { uniform = [0.0, 0.5] }
    tau = { normal = [1.0, 0.2], clip = [0.5, 2.0] }

    [random.vehicles.<id>]       the start of a listed vehicle: lane, angle_deg, speed_mps,
    speed_mps = { uniform = [4, 6] }     desired_speed_mps
    lane = { same_as = "SV" }            lane only: the (drawn) lane of another listed vehicle
    lane = { adjacent_to = "SV" }        lane only: the lane beside it (lane + 1 if the
                                         network has it, else lane - 1: the other lane of two)

Placement: with ``spread = j`` the generated HDVs of each lane are spaced evenly around the ring
from a random phase, each moved by a uniform jitter in [-j, j] degrees. A generated HDV whose
centre is closer to an already placed vehicle in its lane than half their lengths plus
``min_clearance_m`` (arc length on the lane centre) is moved to a uniformly drawn angle, up to
200 tries, in a fixed order (listed vehicles first, then HDVs by index), so placement is a
function of the seed alone. A vehicle that still overlaps (a nearly full lane, whose free places
are too narrow for random tries to hit) takes one of the free angles of a ``FREE_GRID_DEG`` grid,
drawn uniformly from the same stream; only when the vehicles before it leave no gap of its length
does sampling fail (:class:`PlacementError`): the batch records that run as failed, with the
reason.

Relative lanes (``same_as``, ``adjacent_to``) draw nothing: they are resolved after every listed
vehicle's own draws, from the vehicle they name, which must be another listed vehicle whose lane
is fixed or drawn (not itself relative). A study can so put the ego in a random lane with the PV
ahead of it in the same lane and a vehicle alongside in the other.

Streams: each quantity draws from its own generator, ``default_rng(SeedSequence([seed, 1,
crc32(name)]))`` (``name`` like ``"hdv.speed_mps"``), so changing one distribution does not move
the others' draws, and the planner's generator (``default_rng(seed)``) stays separate.
"""

from __future__ import annotations

import copy
import math
import zlib
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from afep_sumo.core.lanes import paper_lane_to_index
from afep_sumo.errors import ConfigError, unknown_key
from afep_sumo.scenario.model import CAR_FOLLOWING_PARAMS, Scenario
from afep_sumo.sim.setup import VehicleSpec, VehicleType

#: Stream tag of scenario sampling (the planner uses ``default_rng(seed)`` directly).
STREAM_TAG = 1
#: How often a generated HDV that overlaps another is moved before sampling gives up.
MAX_PLACEMENT_TRIES = 200
#: Sampled floats are rounded to this many decimals (keeps scenario.toml readable).
DECIMALS = 6

_KINDS = ("uniform", "normal", "choice", "integer", "spread")
_HDV_KEYS = ("count", "lane", "angle_deg", "speed_mps", "desired_speed_mps", "vtype",
             "replace_listed", "min_clearance_m", "id_prefix")
_VEHICLE_KEYS = ("lane", "angle_deg", "speed_mps", "desired_speed_mps")
#: Lanes given relative to another listed vehicle (``random.vehicles.<id>.lane`` only).
_RELATIVE_LANES = ("same_as", "adjacent_to")


class PlacementError(ValueError):
    """Sampled vehicles could not be placed without overlap."""


@dataclass(frozen=True)
class Dist:
    """One checked distribution. ``args`` are the numbers (or choices) after the kind."""

    kind: str  # "const", "uniform", "normal", "choice", "integer", "spread",
    #            "same_as", "adjacent_to" (args: the other vehicle's id; resolved, never drawn)
    args: tuple[Any, ...]
    clip: tuple[float, float] | None = None
    weights: tuple[float, ...] | None = None

    def support(self) -> tuple[float, float]:
        """Smallest and largest value it can produce (numeric kinds)."""
        if self.kind in ("const", "uniform", "integer"):
            return float(self.args[0]), float(self.args[-1])
        if self.kind == "choice":
            return float(min(self.args)), float(max(self.args))
        if self.kind == "normal":
            return self.clip if self.clip is not None else (-math.inf, math.inf)
        raise AssertionError(self.kind)

    def draw(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """``size`` independent values, shape (size,) (objects for string choices)."""
        if self.kind == "const":
            return np.full(size, self.args[0], dtype=object if isinstance(self.args[0], str)
                           else None)
        if self.kind == "uniform":
            return rng.uniform(self.args[0], self.args[1], size)
        if self.kind == "normal":
            x = rng.normal(self.args[0], self.args[1], size)
            return np.clip(x, *self.clip) if self.clip is not None else x
        if self.kind == "integer":
            return rng.integers(self.args[0], self.args[1], size, endpoint=True)
        if self.kind == "choice":
            p = None
            if self.weights is not None:
                w = np.asarray(self.weights, dtype=float)
                p = w / w.sum()
            index = rng.choice(len(self.args), size=size, p=p)
            return np.array(self.args, dtype=object)[index]
        raise AssertionError(self.kind)


@dataclass(frozen=True)
class HdvSpec:
    count: Dist
    lane: Dist | None
    angle: Dist
    speed: Dist
    desired: Dist | None
    vtype: Dist
    replace_listed: bool
    min_clearance_m: float
    id_prefix: str


@dataclass(frozen=True)
class RandomSpec:
    """The checked ``[random]`` table."""

    hdv: HdvSpec | None
    car_following: tuple[tuple[str, Dist], ...]
    vehicles: tuple[tuple[str, tuple[tuple[str, Dist], ...]], ...]


# ---------------------------------------------------------------------------------------------
# parsing


def _kind(value: Any) -> str:
    return {bool: "a boolean", str: "a string", int: "an integer", float: "a number",
            list: "an array", dict: "a table"}.get(type(value), type(value).__name__)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _pair(source: str, key: str, value: Any, what: str) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) == 2 and all(_is_number(v) for v in value)):
        raise ConfigError(source, key, f"{what} must be an array of two numbers, got {value!r}")
    return float(value[0]), float(value[1])


def parse_dist(source: str, key: str, value: Any, *, integer: bool = False,
               lo: float = -math.inf, hi: float = math.inf, spread: bool = False,
               strings: bool = False) -> Dist:
    """Check one distribution value; raise ConfigError naming ``key`` when it is unusable.

    Parameters
    ----------
    integer : bool
        The quantity is an integer (count, lane): only integers, ``integer`` and ``choice`` of
        integers.
    lo, hi : float
        Allowed range; every value the distribution can produce must lie in it.
    spread : bool
        Allow ``{ spread = jitter_deg }`` (placement of generated HDVs).
    strings : bool
        The quantity is a name (vtype): a string or a ``choice`` of strings.
    """
    if strings:
        if isinstance(value, str):
            return Dist("const", (value,))
        if not (isinstance(value, dict) and set(value) <= {"choice", "weights"}
                and "choice" in value):
            raise ConfigError(source, key, f"must be a string or {{ choice = [...] }}, "
                                           f"got {value!r}")
        choices = value["choice"]
        if not (isinstance(choices, list) and choices and all(isinstance(c, str)
                                                              for c in choices)):
            raise ConfigError(source, key, f"choice must be a non-empty array of strings, "
                                           f"got {choices!r}")
        return Dist("choice", tuple(choices), weights=_weights(source, key, value, len(choices)))
    if _is_number(value):
        if integer and not isinstance(value, int):
            raise ConfigError(source, key, f"must be an integer, got {value!r}")
        dist = Dist("const", (value,))
    elif isinstance(value, dict):
        kinds = [k for k in value if k in _KINDS]
        if len(kinds) != 1:
            raise ConfigError(source, key, "must be a number or a table with exactly one of "
                                           f"{', '.join(_KINDS)}; got {value!r}")
        kind = kinds[0]
        extra = set(value) - {kind} - ({"clip"} if kind == "normal" else set()) - (
            {"weights"} if kind == "choice" else set())
        if extra:
            raise ConfigError(source, key, f"unknown key {min(extra)!r} in a {kind} distribution")
        dist = _parse_kind(source, key, kind, value, integer=integer, spread=spread)
    else:
        raise ConfigError(source, key, f"must be a number or a distribution table, "
                                       f"got {_kind(value)}")
    if dist.kind != "spread":
        a, b = dist.support()
        if a < lo or b > hi:
            hint = " (give clip = [lo, hi])" if dist.kind == "normal" and dist.clip is None else ""
            raise ConfigError(source, key, f"values must lie in [{lo:g}, {hi:g}], but this "
                                           f"distribution gives [{a:g}, {b:g}]{hint}")
    return dist


def _parse_kind(source: str, key: str, kind: str, value: dict[str, Any], *, integer: bool,
                spread: bool) -> Dist:
    arg = value[kind]
    if kind == "uniform":
        if integer:
            raise ConfigError(source, key, "is an integer: use { integer = [a, b] } or choice")
        a, b = _pair(source, key, arg, "uniform")
        if a > b:
            raise ConfigError(source, key, f"uniform needs a <= b, got {arg!r}")
        return Dist("uniform", (a, b))
    if kind == "normal":
        if integer:
            raise ConfigError(source, key, "is an integer: use { integer = [a, b] } or choice")
        mu, sd = _pair(source, key, arg, "normal")
        if sd < 0.0:
            raise ConfigError(source, key, f"normal needs sd >= 0, got {sd!r}")
        clip = None
        if "clip" in value:
            clip = _pair(source, key, value["clip"], "clip")
            if clip[0] > clip[1]:
                raise ConfigError(source, key, f"clip needs lo <= hi, got {value['clip']!r}")
        return Dist("normal", (mu, sd), clip=clip)
    if kind == "integer":
        if not (isinstance(arg, list) and len(arg) == 2
                and all(isinstance(v, int) and not isinstance(v, bool) for v in arg)):
            raise ConfigError(source, key, f"integer must be an array of two integers, "
                                           f"got {arg!r}")
        if arg[0] > arg[1]:
            raise ConfigError(source, key, f"integer needs a <= b, got {arg!r}")
        return Dist("integer", (int(arg[0]), int(arg[1])))
    if kind == "choice":
        ok = isinstance(arg, list) and arg and all(
            _is_number(v) and (not integer or isinstance(v, int)) for v in arg)
        if not ok:
            what = "integers" if integer else "numbers"
            raise ConfigError(source, key, f"choice must be a non-empty array of {what}, "
                                           f"got {arg!r}")
        return Dist("choice", tuple(arg), weights=_weights(source, key, value, len(arg)))
    # spread
    if not spread:
        raise ConfigError(source, key, "spread is only for random.hdv.angle_deg")
    if not (_is_number(arg) and 0.0 <= arg < 180.0):
        raise ConfigError(source, key, f"spread is the jitter in degrees, in [0, 180), "
                                       f"got {arg!r}")
    return Dist("spread", (float(arg),))


def _weights(source: str, key: str, value: dict[str, Any], n: int) -> tuple[float, ...] | None:
    if "weights" not in value:
        return None
    w = value["weights"]
    if not (isinstance(w, list) and len(w) == n and all(_is_number(x) and x >= 0 for x in w)
            and sum(w) > 0):
        raise ConfigError(source, key, f"weights must be {n} non-negative numbers with a "
                                       f"positive sum, got {w!r}")
    return tuple(float(x) for x in w)


def _table(source: str, key: str, value: Any, allowed: tuple[str, ...] | None) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(source, key, f"must be a table, got {_kind(value)}")
    if allowed is not None:
        unknown = sorted(set(value) - set(allowed))
        if unknown:
            raise ConfigError(source, f"{key}.{unknown[0]}",
                              unknown_key(unknown[0], allowed, list_known=True))
    return value


def build_spec(raw: dict[str, Any], *, source: str, vehicles: tuple[VehicleSpec, ...],
               vtypes: dict[str, VehicleType]) -> RandomSpec:
    """The typed form of a ``[random]`` table; ConfigError naming the key for any problem."""
    top = _table(source, "random", raw, ("hdv", "car_following", "vehicles"))
    hdv = None
    if "hdv" in top:
        hdv = _hdv_spec(source, _table(source, "random.hdv", top["hdv"], _HDV_KEYS),
                        vehicles, vtypes)
    cf = []
    raw_cf = _table(source, "random.car_following", top.get("car_following", {}),
                    tuple(CAR_FOLLOWING_PARAMS))
    for name in sorted(raw_cf):
        lo, hi = CAR_FOLLOWING_PARAMS[name]
        cf.append((name, parse_dist(source, f"random.car_following.{name}", raw_cf[name],
                                    lo=lo, hi=hi)))
    listed = {v.id: v for v in vehicles}
    per_vehicle = []
    raw_vehicles = _table(source, "random.vehicles", top.get("vehicles", {}), None)
    for vid in raw_vehicles:  # file order
        key = f"random.vehicles.{vid}"
        if vid not in listed:
            raise ConfigError(source, key, f"no listed vehicle with id {vid!r}")
        body = _table(source, key, raw_vehicles[vid], _VEHICLE_KEYS)
        vmax = vtypes[listed[vid].vtype].max_speed_mps
        bounds = {"lane": (1, 16), "angle_deg": (-360.0, 360.0), "speed_mps": (0.0, vmax),
                  "desired_speed_mps": (0.0, vmax)}
        dists = []
        for name in _VEHICLE_KEYS:
            if name not in body:
                continue
            if name == "lane" and _is_relative(body[name]):
                dists.append((name, _relative_lane(source, f"{key}.lane", body[name], vid,
                                                   listed)))
                continue
            dists.append((name, parse_dist(source, f"{key}.{name}", body[name],
                                           integer=name == "lane", lo=bounds[name][0],
                                           hi=bounds[name][1])))
        per_vehicle.append((vid, tuple(dists)))
    relative = {vid: dist.args[0] for vid, dists in per_vehicle for name, dist in dists
                if name == "lane" and dist.kind in _RELATIVE_LANES}
    for vid, other in relative.items():
        if other in relative:
            raise ConfigError(source, f"random.vehicles.{vid}.lane",
                              f"refers to {other!r}, whose lane is itself relative; refer to a "
                              f"vehicle whose lane is fixed or drawn")
    return RandomSpec(hdv=hdv, car_following=tuple(cf), vehicles=tuple(per_vehicle))


def _is_relative(value: Any) -> bool:
    return isinstance(value, dict) and any(k in value for k in _RELATIVE_LANES)


def _relative_lane(source: str, key: str, value: dict[str, Any], vid: str,
                   listed: dict[str, VehicleSpec]) -> Dist:
    """``{ same_as = "SV" }`` or ``{ adjacent_to = "SV" }``: a lane from another vehicle's."""
    if len(value) != 1:
        raise ConfigError(source, key, f"a relative lane is exactly one of "
                                       f"{', '.join(_RELATIVE_LANES)}; got {value!r}")
    kind, other = next(iter(value.items()))
    if not (isinstance(other, str) and other in listed):
        raise ConfigError(source, key, f"{kind} must name a listed vehicle (known: "
                                       f"{', '.join(listed)}), got {other!r}")
    if other == vid:
        raise ConfigError(source, key, f"{kind} names the vehicle itself")
    return Dist(kind, (other,))


def _hdv_spec(source: str, body: dict[str, Any], vehicles: tuple[VehicleSpec, ...],
              vtypes: dict[str, VehicleType]) -> HdvSpec:
    key = "random.hdv"
    for required in ("count", "speed_mps"):
        if required not in body:
            raise ConfigError(source, f"{key}.{required}", "missing")
    vtype = parse_dist(source, f"{key}.vtype", body.get("vtype", "passenger"), strings=True)
    for name in vtype.args:
        if name not in vtypes:
            raise ConfigError(source, f"{key}.vtype",
                              f"no vehicle type {name!r} (known: {', '.join(sorted(vtypes))})")
    vmax = min(vtypes[name].max_speed_mps for name in vtype.args)
    replace_listed = body.get("replace_listed", False)
    if not isinstance(replace_listed, bool):
        raise ConfigError(source, f"{key}.replace_listed",
                          f"must be true or false, got {_kind(replace_listed)}")
    clearance = body.get("min_clearance_m", 1.0)
    if not (_is_number(clearance) and 0.0 <= clearance <= 100.0):
        raise ConfigError(source, f"{key}.min_clearance_m",
                          f"must be a number in [0, 100], got {clearance!r}")
    prefix = body.get("id_prefix", "rhdv")
    if not (isinstance(prefix, str) and prefix and not any(c.isspace() for c in prefix)):
        raise ConfigError(source, f"{key}.id_prefix",
                          f"must be a non-empty name without spaces, got {prefix!r}")
    clash = [v.id for v in vehicles if v.id.startswith(prefix)]
    if clash:
        raise ConfigError(source, f"{key}.id_prefix",
                          f"listed vehicle {clash[0]!r} starts with {prefix!r}; choose another")
    return HdvSpec(
        count=parse_dist(source, f"{key}.count", body["count"], integer=True, lo=0, hi=1000),
        lane=(parse_dist(source, f"{key}.lane", body["lane"], integer=True, lo=1, hi=16)
              if "lane" in body else None),
        angle=parse_dist(source, f"{key}.angle_deg", body.get("angle_deg", {"spread": 0.0}),
                         lo=-360.0, hi=360.0, spread=True),
        speed=parse_dist(source, f"{key}.speed_mps", body["speed_mps"], lo=0.0, hi=vmax),
        desired=(parse_dist(source, f"{key}.desired_speed_mps", body["desired_speed_mps"],
                            lo=0.0, hi=vmax) if "desired_speed_mps" in body else None),
        vtype=vtype,
        replace_listed=replace_listed,
        min_clearance_m=float(clearance),
        id_prefix=prefix,
    )


def parse_random(raw: Any, *, source: str, vehicles: tuple[VehicleSpec, ...],
                 vtypes: dict[str, VehicleType]) -> dict[str, Any]:
    """Check a scenario's ``[random]`` table at load time; return it as a plain dict (a copy).

    Raises ConfigError naming the file, the key (``random.hdv.speed_mps``) and the problem.
    """
    if not isinstance(raw, dict):
        raise ConfigError(source, "random", f"must be a table, got {_kind(raw)}")
    build_spec(raw, source=source, vehicles=vehicles, vtypes=vtypes)
    return copy.deepcopy(raw)


# ---------------------------------------------------------------------------------------------
# sampling


def stream(seed: int, name: str) -> np.random.Generator:
    """The generator of one sampled quantity: ``SeedSequence([seed, 1, crc32(name)])``."""
    return np.random.default_rng(np.random.SeedSequence(
        [int(seed), STREAM_TAG, zlib.crc32(name.encode())]))


def _wrap_deg(angle: float) -> float:
    """Angle in [-180, 180) [deg]."""
    return (angle + 180.0) % 360.0 - 180.0


def _r(x: Any) -> float:
    return round(float(x), DECIMALS)


def sample_scenario(scenario: Scenario, seed: int, lane_radii: tuple[float, ...]) -> Scenario:
    """The concrete scenario of one run: ``scenario`` with its ``[random]`` table drawn.

    Parameters
    ----------
    scenario : Scenario
        The loaded scenario (``random`` may be empty: then only the seed is set).
    seed : int
        The run's seed; it also becomes ``simulation.seed``.
    lane_radii : tuple of float, length n_lanes
        Centre radius [m] of SUMO lane index k (for the overlap test and the default lanes).

    Returns
    -------
    Scenario
        ``random`` empty, ``simulation.seed == seed``; a pure function of the arguments.

    Raises
    ------
    PlacementError
        A generated HDV found no free place, or a lane the network lacks was drawn.
    """
    base = scenario.with_seed(seed)
    if not scenario.random:
        return base
    spec = build_spec(scenario.random, source=scenario.source, vehicles=scenario.vehicles,
                      vtypes=scenario.vtypes)
    vehicles = list(scenario.vehicles)
    overrides = dict(spec.vehicles)
    relative: dict[int, Dist] = {}
    for i, v in enumerate(vehicles):
        if v.id not in overrides:
            continue
        changes: dict[str, Any] = {}
        for name, dist in overrides[v.id]:
            if dist.kind in _RELATIVE_LANES:
                relative[i] = dist
                continue
            value = dist.draw(stream(seed, f"vehicles.{v.id}.{name}"), 1)[0]
            changes[name] = int(value) if name == "lane" else _r(value)
        vehicles[i] = replace(v, **changes)
    lane_of = {v.id: v.lane for v in vehicles}  # after the draws; references are not chained
    for i, dist in relative.items():
        vehicles[i] = replace(vehicles[i], lane=_resolve_lane(dist, lane_of, len(lane_radii),
                                                              vehicles[i].id))
    hdv = scenario.hdv
    if spec.car_following:
        cf = dict(hdv.car_following)
        for name, dist in spec.car_following:
            cf[name] = _r(dist.draw(stream(seed, f"car_following.{name}"), 1)[0])
        hdv = replace(hdv, car_following=tuple(sorted(cf.items())))
    if spec.hdv is not None:
        if spec.hdv.replace_listed:
            vehicles = [v for v in vehicles if v.role != "HDV"]
        vehicles += _generate_hdvs(spec.hdv, seed, vehicles, scenario.vtypes, lane_radii)
    return replace(base, vehicles=tuple(vehicles), hdv=hdv, random={})


def _resolve_lane(dist: Dist, lane_of: dict[str, int], n_lanes: int, vid: str) -> int:
    """The paper lane of a relative-lane vehicle ``vid`` on a network of ``n_lanes``."""
    other = dist.args[0]
    lane = lane_of[other]
    if dist.kind == "same_as":
        return lane
    if lane + 1 <= n_lanes:
        return lane + 1
    if lane - 1 >= 1:
        return lane - 1
    raise PlacementError(f"random.vehicles.{vid}.lane: no lane adjacent to {other}'s lane "
                         f"{lane} (the network has lanes 1-{n_lanes})")


def _generate_hdvs(spec: HdvSpec, seed: int, placed: list[VehicleSpec],
                   vtypes: dict[str, VehicleType], lane_radii: tuple[float, ...]
                   ) -> list[VehicleSpec]:
    n_lanes = len(lane_radii)
    n = int(spec.count.draw(stream(seed, "hdv.count"), 1)[0])
    if n == 0:
        return []
    lane_dist = spec.lane or Dist("integer", (1, n_lanes))
    lanes = lane_dist.draw(stream(seed, "hdv.lane"), n).astype(int)
    bad = sorted(set(lanes.tolist()) - set(range(1, n_lanes + 1)))
    if bad:
        raise PlacementError(f"random.hdv.lane drew lane {bad[0]}, which the network lacks "
                             f"(lanes 1-{n_lanes})")
    speeds = spec.speed.draw(stream(seed, "hdv.speed_mps"), n)
    desired = (spec.desired.draw(stream(seed, "hdv.desired_speed_mps"), n)
               if spec.desired is not None else np.zeros(n))
    types = spec.vtype.draw(stream(seed, "hdv.vtype"), n)
    angles = np.empty(n)
    rng_angle = stream(seed, "hdv.angle_deg")
    if spec.angle.kind == "spread":
        jitter = spec.angle.args[0]
        for lane in range(1, n_lanes + 1):  # lanes in order: a fixed sequence of draws
            idx = np.flatnonzero(lanes == lane)
            if idx.size == 0:
                continue
            pitch = 360.0 / idx.size
            phase = rng_angle.uniform(0.0, pitch)
            angles[idx] = (phase + pitch * np.arange(idx.size)
                           + rng_angle.uniform(-jitter, jitter, idx.size))
    else:
        angles[:] = spec.angle.draw(rng_angle, n)

    rng_retry = stream(seed, "hdv.placement")
    width = max(3, len(str(n - 1)))
    occupied: list[tuple[int, float, float]] = [
        (v.lane, v.angle_deg, vtypes[v.vtype].length_m) for v in placed]
    out = []
    for k in range(n):
        lane, length = int(lanes[k]), vtypes[str(types[k])].length_m
        radius = lane_radii[paper_lane_to_index(lane)]
        angle = _wrap_deg(float(angles[k]))
        for _ in range(MAX_PLACEMENT_TRIES):
            if _free(lane, angle, length, radius, occupied, spec.min_clearance_m):
                break
            angle = float(rng_retry.uniform(-180.0, 180.0))
        else:
            # a nearly full lane: the free places left may be too narrow for random tries to
            # hit; take one of them at random (seeds that place by trial never come here)
            free = _free_angles(lane, length, radius, occupied, spec.min_clearance_m)
            if free.size == 0:
                raise PlacementError(
                    f"random.hdv: no free place for {spec.id_prefix}{k:0{width}d} in lane "
                    f"{lane}: the vehicles placed before it leave no gap of its length and "
                    f"{spec.min_clearance_m:g} m clearance (too many HDVs for the lane?)")
            angle = float(free[rng_retry.integers(free.size)])
        occupied.append((lane, angle, length))
        out.append(VehicleSpec(
            id=f"{spec.id_prefix}{k:0{width}d}", role="HDV", lane=lane, angle_deg=_r(angle),
            speed_mps=_r(speeds[k]), vtype=str(types[k]), desired_speed_mps=_r(desired[k])))
    return out


#: The grid [deg] on which a nearly full lane's free places are searched (2 cm at 65 m).
FREE_GRID_DEG = 0.02


def _free_angles(lane: int, length: float, radius: float,
                 occupied: list[tuple[int, float, float]], clearance: float) -> np.ndarray:
    """Every angle of a ``FREE_GRID_DEG`` grid over [-180, 180) where :func:`_free` holds."""
    grid = np.arange(-180.0, 180.0, FREE_GRID_DEG)
    ok = np.ones(grid.size, dtype=bool)
    for other_lane, other_angle, other_length in occupied:
        if other_lane != lane:
            continue
        gap_deg = np.abs((grid - other_angle + 180.0) % 360.0 - 180.0)
        ok &= np.radians(gap_deg) * radius >= 0.5 * (length + other_length) + clearance + 1e-4
    free = grid[ok]
    # the grid's own test is _free's (the same margin); keep only what _free accepts
    return np.array([a for a in free if _free(lane, float(a), length, radius, occupied,
                                              clearance)])


def _free(lane: int, angle: float, length: float, radius: float,
          occupied: list[tuple[int, float, float]], clearance: float) -> bool:
    """True when a vehicle at ``angle`` keeps ``clearance`` [m] from every one in its lane."""
    for other_lane, other_angle, other_length in occupied:
        if other_lane != lane:
            continue
        gap_deg = abs(_wrap_deg(angle - other_angle))
        # rounding of the written angle (1e-6 deg) moves a centre by < 2e-6 m: keep a margin
        if math.radians(gap_deg) * radius < 0.5 * (length + other_length) + clearance + 1e-4:
            return False
    return True
