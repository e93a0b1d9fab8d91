"""The scenario format, generated from the code that reads it: JSON Schema and Markdown.

Every table's keys come from :mod:`afep_sumo.scenario.config` (its
:class:`~afep_sumo.scenario.config.Key` tables, which also check a file), the ``[planner]``
keys from the declarations of :mod:`afep_sumo.core.params` (each field's group, default, unit,
range and meaning, declared beside it, which also check the values). So the reference cannot
drift from the code: regenerate it with
``afep-sumo schema --format markdown --out docs/scenarios.md`` (a test compares the committed
file with this module's output).

No paper equation is implemented here.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from afep_sumo.core.params import PlannerParams, param_specs
from afep_sumo.scenario import config, randomize
from afep_sumo.scenario.config import Key

#: Units read from a key's name, longest suffix first.
_SUFFIX_UNITS: tuple[tuple[str, str], ...] = (
    ("_mps_per_rad", "m/s/rad"), ("_mps3", "m/s^3"), ("_mps2", "m/s^2"), ("_mps", "m/s"),
    ("_radps", "rad/s"), ("_1pm", "1/m"), ("_deg", "deg"), ("_rad", "rad"), ("_ms", "ms"),
    ("_m", "m"), ("_s", "s"), ("_g", "g"),
)


def unit_of(key: Key) -> str:
    """The key's unit: given, else from its name's suffix, else ``-`` (none)."""
    if key.unit is not None:
        return key.unit
    for suffix, unit in _SUFFIX_UNITS:
        if key.name.endswith(suffix):
            return unit
    if key.kind in ("number", "integer"):
        return "-"
    return ""


# ---------------------------------------------------------------------------------------------
# [planner] from PlannerParams


def planner_keys() -> list[tuple[str, Key]]:
    """(group title, Key) of every PlannerParams field, in its order, from its declaration
    (:func:`afep_sumo.core.params.param_specs`)."""
    defaults = PlannerParams()
    out = []
    for name, spec in param_specs().items():
        default = getattr(defaults, name)
        if spec.choices is not None:
            key = Key(name, "string", default, spec.doc, choices=spec.choices, unit="")
        else:
            kind = "integer" if isinstance(default, int) else "number"
            key = Key(name, kind, default, spec.doc, spec.lo, spec.hi, spec.lo_open,
                      unit=spec.unit)
        out.append((spec.group.title, key))
    return out


# ---------------------------------------------------------------------------------------------
# the tables


@dataclass(frozen=True)
class Table:
    path: str  # "simulation", "vtypes.<name>", "vehicles" (an array of tables)
    title: str
    about: str
    keys: tuple[tuple[str, Key], ...]  # (group, key)
    array: bool = False


def tables() -> list[Table]:
    def plain(keys: dict[str, Key]) -> tuple[tuple[str, Key], ...]:
        return tuple(("", k) for k in keys.values())

    return [
        Table("scenario", "[scenario]", "What the scenario is and on which road.",
              plain(config.SCENARIO_KEYS)),
        Table("simulation", "[simulation]", "SUMO's clock, seed and models.",
              plain(config.SIMULATION_KEYS)),
        Table("hdv", "[hdv]", "How SUMO drives the human-driven vehicles (HDVs).",
              plain(config.HDV_KEYS)),
        Table("hdv.car_following", "[hdv.car_following]",
              "SUMO vType attributes of every HDV (SUMO's own names, so SUMO's units); "
              "unset: SUMO's default for the model.", plain(config.CAR_FOLLOWING_KEYS)),
        Table("vtypes.<name>", "[vtypes.NAME]", "Vehicle types. `passenger` exists with these "
              "defaults; a table of that name changes it, any other name adds a type.",
              plain(config.VTYPE_KEYS)),
        Table("vehicles", "[[vehicles]]", "The vehicles at the start, one table each: the "
              "paper's tuple (lane, angle, speed) with an id, a role and a type.",
              plain(config.VEHICLE_KEYS), array=True),
        Table("output", "[output]", "Which files a run writes. Unset keys take the command's "
              "default (`afep-sumo run` and `afep-sumo batch` differ); `--outputs` overrides "
              "the table.", plain(config.OUTPUT_KEYS)),
        Table("planner", "[planner]", "Coefficients and limits of the AFEP planner "
              "(`afep_sumo/core/params.py`, where each has its equation; see "
              "docs/paper_mapping.md).", tuple(planner_keys())),
    ]


# ---------------------------------------------------------------------------------------------
# JSON Schema


def _json_value(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _key_schema(key: Key) -> dict[str, Any]:
    kind = {"number": "number", "integer": "integer", "boolean": "boolean",
            "string": "string"}[key.kind]
    out: dict[str, Any] = {"type": kind}
    unit = unit_of(key)
    out["description"] = key.description + (f" [{unit}]" if unit and unit != "-" else "")
    if key.choices:
        out["enum"] = list(key.choices)
    if key.kind in ("number", "integer"):
        if math.isfinite(key.lo):
            out["exclusiveMinimum" if key.lo_open else "minimum"] = key.lo
        if math.isfinite(key.hi):
            out["maximum"] = key.hi
    if key.default is not None and isinstance(key.default, bool | int | float) and not (
            key.kind == "boolean" and isinstance(key.default, str)):
        out["default"] = _json_value(key.default)
    elif isinstance(key.default, str) and key.kind == "string" and not key.default.startswith("<"):
        out["default"] = key.default
    return out


def json_schema() -> dict[str, Any]:
    """The scenario format as a JSON Schema (draft 2020-12) document."""
    props: dict[str, Any] = {}
    for t in tables():
        obj = {"type": "object", "description": t.about, "additionalProperties": False,
               "properties": {k.name: _key_schema(k) for _, k in t.keys}}
        required = [k.name for _, k in t.keys if k.required]
        if required:
            obj["required"] = required
        if t.path == "hdv.car_following":
            props["hdv"]["properties"]["car_following"] = obj
        elif t.path == "vtypes.<name>":
            props["vtypes"] = {"type": "object", "description": t.about,
                               "additionalProperties": obj}
        elif t.array:
            props[t.path] = {"type": "array", "items": obj}
        else:
            props[t.path] = obj
    props["random"] = {"type": "object", "description": "distributions a Monte Carlo study "
                       "draws from each run's seed; see docs/batch.md"}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "https://afep-sumo/scenario.schema.json",
        "title": "afep-sumo scenario (TOML)",
        "type": "object",
        "additionalProperties": False,
        "required": ["vehicles"],
        "properties": props,
    }


def json_schema_text() -> str:
    return json.dumps(json_schema(), indent=2) + "\n"


# ---------------------------------------------------------------------------------------------
# Markdown


def _fmt(value: Any) -> str:
    if value is None:
        return "required"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return _num(value)
    if isinstance(value, str) and value.startswith("<"):
        return value.strip("<>")
    if isinstance(value, str) and not value.startswith(("run:", "SUMO")):
        return f'"{value}"'
    return str(value)


def _num(x: float) -> str:
    if float(x).is_integer() and abs(x) < 1e6:
        return str(int(x))
    if float(x).is_integer() and abs(x) >= 1e6 and x == 2**31 - 1:
        return "2^31-1"
    text = f"{x:g}"
    return text.replace("e+0", "e").replace("e+", "e")


def _range(key: Key) -> str:
    if key.choices:
        return ", ".join(f"`{c}`" for c in key.choices)
    if key.kind not in ("number", "integer"):
        return ""
    if not (math.isfinite(key.lo) or math.isfinite(key.hi)):
        return ""
    left = "(" if key.lo_open else "["
    lo = _num(key.lo) if math.isfinite(key.lo) else "-inf"
    hi = _num(key.hi) if math.isfinite(key.hi) else "inf"
    return f"{left}{lo}, {hi}]" + (" integer" if key.kind == "integer" else "")


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def markdown_reference() -> str:
    """``docs/scenarios.md``: every key with its type, unit, range, default and meaning."""
    out = [
        "# Scenario files: the format reference",
        "",
        "<!-- Generated by `afep-sumo schema --format markdown --out docs/scenarios.md` from "
        "afep_sumo/scenario/config.py and afep_sumo/core/params.py; do not edit by hand "
        "(tests/test_schema.py checks it). -->",
        "",
        "A scenario is a TOML file. Every table is optional except `[[vehicles]]` (exactly one "
        "vehicle with role `ego`). Unknown keys are refused with their path and the nearest "
        "known key; every value is checked against the range below when the file is loaded. "
        "`--set TABLE.KEY=VALUE` overrides any key (`--set vehicles.PV.speed_mps=3` for a "
        "vehicle, by id); `afep-sumo run FILE --dump-config` prints the effective scenario; "
        "`afep-sumo schema` prints this format as JSON Schema.",
        "",
        "Units: `m`, `s`, `m/s` (ground speed: SUMO's lane units are 2.2 % off on this ring, see "
        "docs/metrics.md), `deg`, `-` for a pure number. Ranges: `[a, b]` closed, `(a, b]` "
        "open at a.",
        "",
    ]
    for t in tables():
        out += [f"## {t.title}", "", t.about, ""]
        group = None
        header = ["| key | type | unit | range | default | meaning |",
                  "|---|---|---|---|---|---|"]
        opened = False
        for g, key in t.keys:
            if g != group:
                if g:
                    if opened:
                        out.append("")
                    out += [f"### {g}", ""]
                    opened = False
                group = g
            if not opened:
                out += header
                opened = True
            out.append(f"| `{key.name}` | {key.kind} | {unit_of(key) or ''} | {_range(key)} | "
                       f"{_cell(_fmt(key.default))} | {_cell(key.description)} |")
        out.append("")
    out += [
        "## [random]",
        "",
        "Distributions instead of numbers for what a Monte Carlo study varies (extra HDVs, the "
        "start of listed vehicles, car-following parameters), drawn from each run's seed: "
        "`[random.hdv]` (keys " + ", ".join(f"`{k}`" for k in _random_hdv_keys()) + "), "
        "`[random.car_following]` (the keys of `[hdv.car_following]`) and "
        "`[random.vehicles.ID]` (keys " + ", ".join(f"`{k}`" for k in _random_vehicle_keys())
        + "). Syntax and sampling: [batch.md](batch.md).",
        "",
    ]
    return "\n".join(out)


def _random_hdv_keys() -> tuple[str, ...]:

    return randomize._HDV_KEYS


def _random_vehicle_keys() -> tuple[str, ...]:

    return randomize._VEHICLE_KEYS
