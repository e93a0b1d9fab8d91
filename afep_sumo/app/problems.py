"""Captured lane-change optimisation problems: the planner's input of one decision, as JSON.

A problem file holds what :class:`afep_sumo.core.planner.LaneChangeProblem` is built from -
the :class:`~afep_sumo.core.scene.Scene` at the moment of the plan, the target lane and the
:class:`~afep_sumo.core.params.PlannerParams` used (a replan's narrowed duration bounds
included) - plus the name of the network, from which the reference path is rebuilt (it is not
serialised: the same net file and :data:`afep_sumo.sim.road.REFERENCE_SMOOTHING_M` give the same
path). Optionally it carries where it came from (``source``) and the best known optimum
(``reference``, written by ``benchmarks/capture_problems.py``).

Floats are written by :func:`json.dumps`, i.e. by ``float.__repr__``, the shortest string that
reads back to the same double, so a file round-trips exactly: the rebuilt problem's cost is
bit-identical to the captured one. No paper equation is implemented here.

Layout (``format = "afep-sumo/lane-change-problem"``, ``version = 1``)::

    {"format": ..., "version": 1, "name": "case1", "network": "ring.net.xml",
     "target_lane": 0, "params": {<every PlannerParams field>},
     "scene": {"time", "ego", "front", "rear", "adjacent_leaders", "adjacent_followers",
               "road", "ref_curvature"},
     "source": {...}, "reference": {"x": [T, v_end], "cost": J, "feasible": true, ...}}

An agent is ``{"state": {VehicleState fields}, "frenet": {FrenetState fields}, "lane", "vid"}``
(or null); the adjacent-lane maps are keyed by the lane index as a string.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.planner import LaneChangeProblem
from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState
from afep_sumo.sim.nets import NETS_DIR, find_network
from afep_sumo.sim.road import load_ring_road

__all__ = [
    "FORMAT",
    "VERSION",
    "CapturedProblem",
    "load_problem",
    "load_problems",
    "problem_from_dict",
    "problem_to_dict",
    "reference_path_for",
    "save_problem",
]

FORMAT = "afep-sumo/lane-change-problem"
VERSION = 1


@dataclass(frozen=True)
class CapturedProblem:
    """One lane-change optimisation problem as captured from a closed-loop run.

    Attributes
    ----------
    name : str
        Identifier (the file stem), e.g. ``"case1"`` or ``"traffic_s3_p0"``.
    scene : Scene
        The decision instant the planner saw.
    target_lane : int
        Lane index of the change.
    params : PlannerParams
        The planner parameters of that plan.
    network : str
        File name of the network in ``sumo_nets/`` (or a path to a ``.net.xml``).
    source : dict
        Provenance (scenario, seed, time, kind of plan ...), free-form JSON values.
    reference : dict or None
        Best known optimum: ``x`` (list of 2 floats), ``cost``, ``feasible`` and how it was found.
    """

    name: str
    scene: Scene
    target_lane: int
    params: PlannerParams
    network: str
    source: dict[str, Any] = field(default_factory=dict)
    reference: dict[str, Any] | None = None

    def build(self, path: ReferencePath | None = None) -> LaneChangeProblem:
        """The :class:`LaneChangeProblem` (``path`` default: rebuilt from :attr:`network`)."""
        if path is None:
            path = reference_path_for(self.network)
        return LaneChangeProblem(self.scene, self.target_lane, path, self.params)


# ----------------------------------------------------------------------------- network
def reference_path_for(network: str) -> ReferencePath:
    """The run's reference path, rebuilt from the network exactly as the runner builds it.

    Parameters
    ----------
    network : str
        ``"ring.net.xml"``, ``"ring"`` (looked up in ``sumo_nets/``) or a path.
    """
    path = find_network(network)
    if path is None:
        raise ValueError(f"network {network!r} not found in {NETS_DIR} nor as a path")
    return load_ring_road(path).path


# ----------------------------------------------------------------------------- encode
def _record(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


def _agent_to(a: Agent | None) -> dict[str, Any] | None:
    if a is None:
        return None
    return {"state": _record(a.state), "frenet": _record(a.frenet), "lane": int(a.lane),
            "vid": a.vid, "merging_into": a.merging_into, "half_extent": a.half_extent}


def problem_to_dict(problem: CapturedProblem) -> dict[str, Any]:
    """The JSON-ready dictionary of a problem (see the module docstring for the layout)."""
    sc = problem.scene
    road = _record(sc.road)
    road["lane_offsets"] = [float(x) for x in sc.road.lane_offsets]
    scene = {
        "time": float(sc.time),
        "ego": _agent_to(sc.ego),
        "front": _agent_to(sc.front),
        "rear": _agent_to(sc.rear),
        "adjacent_leaders": {str(int(k)): _agent_to(v) for k, v in sc.adjacent_leaders.items()},
        "adjacent_followers": {str(int(k)): _agent_to(v)
                               for k, v in sc.adjacent_followers.items()},
        "road": road,
        "ref_curvature": float(sc.ref_curvature),
        "others": [_agent_to(a) for a in sc.others],
    }
    out: dict[str, Any] = {
        "format": FORMAT, "version": VERSION, "name": problem.name,
        "network": problem.network, "target_lane": int(problem.target_lane),
        "params": _record(problem.params), "scene": scene, "source": dict(problem.source),
    }
    if problem.reference is not None:
        out["reference"] = dict(problem.reference)
    return out


# ----------------------------------------------------------------------------- decode
def _typed(cls: type, raw: dict[str, Any], what: str) -> Any:
    """Build dataclass ``cls`` from ``raw``, refusing missing or unknown keys."""
    if not isinstance(raw, dict):
        raise ValueError(f"{what} must be an object, got {type(raw).__name__}")
    names = {f.name for f in fields(cls)}
    unknown = set(raw) - names
    if unknown:
        raise ValueError(f"{what}: unknown keys {sorted(unknown)}")
    kwargs: dict[str, Any] = {}
    for f in fields(cls):
        if f.name not in raw:
            continue  # a default exists, or the constructor names the missing key
        value = raw[f.name]
        # int in a float field (e.g. written by hand) -> float; never bool
        if f.type in ("float", float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        kwargs[f.name] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValueError(f"{what}: {exc}") from None


def _agent_from(raw: dict[str, Any] | None, what: str) -> Agent | None:
    if raw is None:
        return None
    if not isinstance(raw, dict) or set(raw) - {"state", "frenet", "lane", "vid",
                                                "merging_into", "half_extent"}:
        raise ValueError(f"{what} must be an agent object")
    merging = raw.get("merging_into")
    return Agent(state=_typed(VehicleState, raw["state"], f"{what}.state"),
                 frenet=_typed(FrenetState, raw["frenet"], f"{what}.frenet"),
                 lane=int(raw["lane"]), vid=str(raw.get("vid", "")),
                 merging_into=None if merging is None else int(merging),
                 half_extent=float(raw.get("half_extent", 0.0)))


def problem_from_dict(raw: dict[str, Any]) -> CapturedProblem:
    """Inverse of :func:`problem_to_dict`; ValueError naming the key for a malformed input."""
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise ValueError(f"not a lane-change problem (format must be {FORMAT!r})")
    if raw.get("version") != VERSION:
        raise ValueError(f"unsupported version {raw.get('version')!r} (expected {VERSION})")
    try:
        sc = raw["scene"]
        road_raw = dict(sc["road"])
        road_raw["lane_offsets"] = tuple(float(x) for x in road_raw["lane_offsets"])
        scene = Scene(
            time=float(sc["time"]),
            ego=_agent_from(sc["ego"], "scene.ego"),  # type: ignore[arg-type]
            front=_agent_from(sc["front"], "scene.front"),
            rear=_agent_from(sc["rear"], "scene.rear"),
            adjacent_leaders={int(k): _agent_from(v, f"scene.adjacent_leaders[{k}]")
                              for k, v in sc["adjacent_leaders"].items()},
            adjacent_followers={int(k): _agent_from(v, f"scene.adjacent_followers[{k}]")
                                for k, v in sc["adjacent_followers"].items()},
            road=_typed(RoadInfo, road_raw, "scene.road"),
            ref_curvature=float(sc["ref_curvature"]),
            others=tuple(a for a in (_agent_from(v, f"scene.others[{i}]")
                                     for i, v in enumerate(sc.get("others", [])))
                         if a is not None),
        )
        if scene.ego is None:
            raise ValueError("scene.ego must not be null")
        return CapturedProblem(
            name=str(raw["name"]), scene=scene, target_lane=int(raw["target_lane"]),
            params=_typed(PlannerParams, raw["params"], "params"),
            network=str(raw["network"]), source=dict(raw.get("source", {})),
            reference=dict(raw["reference"]) if raw.get("reference") is not None else None,
        )
    except KeyError as exc:
        raise ValueError(f"missing key {exc.args[0]!r}") from None


# ----------------------------------------------------------------------------- files
def save_problem(path: str | Path, problem: CapturedProblem) -> Path:
    """Write ``problem`` as JSON to ``path`` (compact, one key per line at the top)."""
    path = Path(path)
    data = problem_to_dict(problem)
    for key in ("reference", "source"):
        ref = data.get(key)
        if isinstance(ref, dict):
            for k, v in ref.items():
                if isinstance(v, float) and not math.isfinite(v):
                    raise ValueError(f"{key}.{k} must be finite, got {v!r}")
    text = json.dumps(data, indent=None, separators=(",", ":"), sort_keys=False)
    path.write_text(text + "\n", encoding="utf-8")
    return path


def load_problem(path: str | Path) -> CapturedProblem:
    """Read a problem file written by :func:`save_problem`."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from None
    try:
        return problem_from_dict(raw)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def load_problems(directory: str | Path) -> list[CapturedProblem]:
    """Every ``*.json`` problem of ``directory``, sorted by name."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(f"problem directory {directory} does not exist")
    return [load_problem(p) for p in sorted(directory.glob("*.json"))]
