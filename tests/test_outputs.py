"""Outputs sized by the user: [output] / --outputs, batch defaults, compression, dtypes."""

from __future__ import annotations

import gzip
from pathlib import Path

import pandas as pd
import pytest

from afep_sumo.app.cli import main
from afep_sumo.errors import ConfigError
from afep_sumo.scenario.config import parse_outputs
from afep_sumo.sim.setup import BATCH_OUTPUTS, RUN_OUTPUTS, OutputOptions

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "case1.toml"


def test_parse_outputs() -> None:
    assert parse_outputs("trace,gz") == OutputOptions(trace=True, fcd=False, ssm=False,
                                                      compress=True)
    assert parse_outputs("none") == OutputOptions(False, False, False, False)
    assert parse_outputs("all") == OutputOptions(True, True, True, False)
    with pytest.raises(ConfigError, match="--outputs"):
        parse_outputs("trace,fdc")
    assert RUN_OUTPUTS.trace and not RUN_OUTPUTS.fcd and not BATCH_OUTPUTS.fcd
    assert not BATCH_OUTPUTS.trace
    assert OutputOptions(fcd=True).resolved(batch=True) == OutputOptions(False, True, True, True)


@pytest.mark.sumo
def test_outputs_none_writes_the_reports_only(tmp_path: Path) -> None:
    out = tmp_path / "r"
    assert main(["run", str(CASE1), "--out", str(out), "--quiet", "--outputs", "none",
                 "--set", "simulation.duration_s=2"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["events.csv", "run.json",
                                                    "scenario.toml", "summary.csv", "sumo"]
    names = {p.name for p in (out / "sumo").iterdir()}
    assert not names & {"fcd.xml", "ssm.xml", "fcd.xml.gz", "ssm.xml.gz"}
    assert "run.sumocfg" in names and "ego.replay.xml" in names


@pytest.mark.sumo
def test_output_table_and_compression(tmp_path: Path) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(CASE1.read_text() + "\n[output]\nfcd = true\ncompress = true\n")
    out = tmp_path / "r"
    assert main(["run", str(scenario), "--out", str(out), "--quiet",
                 "--set", "simulation.duration_s=2"]) == 0
    assert (out / "trace.csv.gz").is_file() and (out / "sumo" / "fcd.xml.gz").is_file()
    assert (out / "sumo" / "ssm.xml.gz").is_file()
    with gzip.open(out / "sumo" / "fcd.xml.gz", "rt") as fh:
        assert "<fcd-export" in fh.read()
    trace = pd.read_csv(out / "trace.csv.gz")
    assert len(trace) == 4 * 21
    # the same run uncompressed gives the same trace, byte for byte once decompressed
    plain = tmp_path / "p"
    assert main(["run", str(scenario), "--out", str(plain), "--quiet", "--outputs",
                 "trace", "--set", "simulation.duration_s=2"]) == 0
    assert gzip.decompress((out / "trace.csv.gz").read_bytes()) == \
        (plain / "trace.csv").read_bytes()
    assert (out / "trace.csv.gz").read_bytes() == (out / "trace.csv.gz").read_bytes()


@pytest.mark.sumo
def test_batch_default_writes_no_trace_and_no_fcd(tmp_path: Path) -> None:
    out = tmp_path / "b"
    assert main(["batch", str(CASE1), "--seeds", "0:1", "--jobs", "1", "--controller", "sumo",
                 "--out", str(out), "--quiet", "--set", "simulation.duration_s=2"]) == 0
    run_dir = out / "runs" / "case1" / "sumo" / "seed_0"
    names = {p.name for p in run_dir.iterdir()}
    assert "trace.csv" not in names and "trace.csv.gz" not in names
    sumo = {p.name for p in (run_dir / "sumo").iterdir()}
    assert "ssm.xml.gz" in sumo and not {"fcd.xml", "fcd.xml.gz"} & sumo
    assert "run.sumocfg" in sumo and "ring.net.xml.gz" in sumo


STRING_COLUMNS = {"scenario", "controller", "vehicle", "role", "mode", "status", "error",
                  "run_dir", "base_hash", "scenario_hash"}


@pytest.mark.sumo
def test_pandas_reads_the_documented_dtypes(tmp_path: Path) -> None:
    """docs/metrics.md: every column numeric except the listed string columns."""
    out = tmp_path / "b"
    assert main(["batch", str(CASE1), "--seeds", "0:1", "--jobs", "1", "--out", str(out),
                 "--quiet", "--outputs", "trace", "--set", "simulation.duration_s=3"]) == 0
    run_dir = out / "runs" / "case1" / "afep" / "seed_0"
    for path in (run_dir / "summary.csv", run_dir / "trace.csv", out / "runs.csv",
                 out / "aggregate.csv"):
        frame = pd.read_csv(path)
        for col in frame.columns:
            if col in STRING_COLUMNS:
                assert not pd.api.types.is_numeric_dtype(frame[col]) or frame[col].isna().all(), \
                    (path.name, col)
            else:
                assert pd.api.types.is_numeric_dtype(frame[col]), (path.name, col)
    events = pd.read_csv(run_dir / "events.csv", dtype={"other": "string", "reason": "string",
                                                        "status": "string"})
    assert events.empty or pd.api.types.is_numeric_dtype(events["time_s"])
