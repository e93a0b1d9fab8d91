"""The paper's cases with both controllers: the table and figures of docs/reproduction.md.

    .venv/bin/python benchmarks/reproduce_cases.py [--figures]

Runs Cases 1-3 and the traffic scenario with the AFEP controller and with SUMO's own model,
writes the summaries side by side to ``results/reference/cases.csv`` (committed: small
reference results) and prints them as a markdown table. With ``--figures`` it also plots the
AFEP runs and copies the figures used by the docs into ``docs/figures/``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from afep_sumo.app.cli import main  # noqa: E402
from afep_sumo.report.files import write_csv_atomic  # noqa: E402

SCENARIOS = ("case1", "case2", "case3", "traffic")
COLUMNS = ("scenario", "controller", "lane_change_start_s", "lane_change_end_s",
           "n_lane_changes", "collisions", "collisions_sumo", "min_gap_m", "min_ttc_s",
           "max_abs_lat_accel_mps2", "max_abs_lat_jerk_mps3", "max_abs_yaw_rate_radps",
           "max_abs_slip_deg", "max_abs_steer_manoeuvre_deg", "limit_violations",
           "mean_speed_mps", "n_plans", "n_fallbacks")
#: (run, figure written by `afep-sumo plot`, name under docs/figures/)
FIGURES = (("case1", "trajectories.png", "case1_trajectories.png"),
           ("case1", "fields.png", "case1_fields.png"),
           ("case1", "dynamics.png", "case1_dynamics.png"),
           ("case2", "trajectories.png", "case2_trajectories.png"),
           ("case2", "dynamics.png", "case2_dynamics.png"),
           ("case3", "snapshots.png", "case3_snapshots.png"))


def reproduce(figures: bool) -> pd.DataFrame:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in SCENARIOS:
            for controller in ("afep", "sumo"):
                out = Path(tmp) / f"{name}_{controller}"
                code = main(["run", str(REPO / "scenarios" / f"{name}.toml"), "--controller",
                             controller, "--out", str(out), "--quiet"])
                if code != 0:
                    raise SystemExit(f"{name} with {controller} failed ({code})")
                rows.append(pd.read_csv(out / "summary.csv").iloc[0])
                if figures and controller == "afep" and any(f[0] == name for f in FIGURES):
                    main(["plot", str(out)])
                    for run, produced, target in FIGURES:
                        if run == name:
                            shutil.copyfile(out / produced, REPO / "docs" / "figures" / target)
    table = pd.DataFrame(rows)[list(COLUMNS)]
    write_csv_atomic(REPO / "results" / "reference" / "cases.csv", table)
    return table


def markdown(table: pd.DataFrame) -> str:
    def cell(v: object) -> str:
        if isinstance(v, float):
            return "-" if v != v else f"{v:.3g}"
        return str(v)

    lines = ["| " + " | ".join(table.columns) + " |", "|" + "---|" * len(table.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in table.itertuples(False)]
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figures", action="store_true")
    print(markdown(reproduce(ap.parse_args().figures)))
