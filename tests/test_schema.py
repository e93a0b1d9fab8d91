"""The scenario format reference is generated from the code and cannot drift from it."""

from __future__ import annotations

import json
import tomllib
from dataclasses import fields
from pathlib import Path

import pytest

from afep_sumo.app.cli import main
from afep_sumo.core.params import PlannerParams
from afep_sumo.scenario.config import OUTPUT_KEYS, SIMULATION_KEYS, VEHICLE_KEYS
from afep_sumo.scenario.schema import json_schema, markdown_reference, planner_keys

REPO = Path(__file__).resolve().parents[1]
REGENERATE = "afep-sumo schema --format markdown --out docs/scenarios.md"


def test_committed_reference_matches_the_generator() -> None:
    committed = (REPO / "docs" / "scenarios.md").read_text(encoding="utf-8")
    assert committed == markdown_reference(), f"docs/scenarios.md is stale: run {REGENERATE}"


def test_every_planner_parameter_documented_with_default_and_bounds() -> None:
    doc = markdown_reference()
    keys = dict((k.name, k) for _, k in planner_keys())
    assert list(keys) == [f.name for f in fields(PlannerParams)]
    for f in fields(PlannerParams):
        assert f"| `{f.name}` |" in doc
    assert keys["delta_max_deg"].default == PlannerParams().delta_max_deg
    assert keys["delta_max_deg"].hi == 90.0 and keys["delta_max_deg"].lo_open
    assert "centre of gravity to rear axle" in keys["lr_m"].description
    assert "or longer, so the body turns at most this much against the lane" in \
        keys["abort_heading_max_deg"].description  # a comment continued on the next line


def test_every_key_has_a_unit_range_and_meaning() -> None:
    doc = markdown_reference()
    for table in (SIMULATION_KEYS, VEHICLE_KEYS, OUTPUT_KEYS):
        for key in table.values():
            assert key.description
            line = next(ln for ln in doc.splitlines() if ln.startswith(f"| `{key.name}` |"))
            assert line.count("|") == 7, line
    assert "| `duration_s` | number | s | (0, 86400] | 60 |" in doc
    assert "| `speed_mps` | number | m/s | [0, 70] | required |" in doc


def _keys_used(data: dict, schema: dict, path: str) -> None:
    props = schema.get("properties")
    for key, value in data.items():
        where = f"{path}.{key}" if path else key
        if props is None:
            extra = schema.get("additionalProperties")
            assert isinstance(extra, dict) or where.startswith("random"), where
            sub = extra if isinstance(extra, dict) else {}
        else:
            assert key in props, f"{where} not in the JSON Schema"
            sub = props[key]
        if isinstance(value, dict) and sub:
            _keys_used(value, sub, where)
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            for item in value:
                _keys_used(item, sub["items"], where)
                for required in sub["items"].get("required", []):
                    assert required in item


@pytest.mark.parametrize("path", sorted((REPO / "scenarios").glob("*.toml")),
                         ids=lambda p: p.name)
def test_shipped_scenarios_fit_the_json_schema(path: Path) -> None:
    _keys_used(tomllib.loads(path.read_text()), json_schema(), "")


def test_schema_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["properties"]["planner"]["properties"]["delta_max_deg"]["maximum"] == 90.0
    out = tmp_path / "scenarios.md"
    assert main(["schema", "--format", "markdown", "--out", str(out)]) == 0
    assert out.read_text() == markdown_reference()
