"""The project's safety study: every safety family and random traffic, AFEP against SUMO.

    .venv/bin/python benchmarks/safety_study.py --seeds-per-family 170 \\
        --random-traffic-seeds 1000 --jobs 2 --out results/safety

Runs, with ``afep-sumo batch ... --controller afep,sumo``, every ``scenarios/safety_*.toml``
family on seeds ``0:N`` and ``scenarios/random_traffic.toml`` on seeds ``0:M`` (two batch
directories under ``--out``, which is outside git: ``results/*`` is ignored), then writes

- ``results/reference/safety_aggregate.csv``: per scenario and controller (and the families
  pooled): runs, collision runs with their Wilson 95 % interval, lane-change completion (all,
  and within the manoeuvre-steering limit of eq. 18), mean speed, the share of runs exceeding
  an eq. 18 limit (all steps, and outside a recorded emergency), lane-change durations;
- ``results/reference/safety_collisions.csv``: every run with a collision, with the time and the
  other vehicle from its ``events.csv``;
- the generated block of ``docs/safety.md`` (between the markers ``<!-- safety-study:begin -->``
  and ``<!-- safety-study:end -->``, so a rerun refreshes it): the per-family table, the goal
  ratios of issue 10 with pass / miss, the collision runs and the failed runs.

Summary columns that a run may not have yet (``n_emergencies``,
``limit_violations_outside_emergency``, ``lc_duration_planned_s``, ``lc_duration_shortest_s``)
are used when present and reported as n/a when absent. ``--no-run`` only re-aggregates an
existing ``--out``; ``--resume`` is passed to the batches (finished runs are kept).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from afep_sumo.core.params import PlannerParams  # noqa: E402
from afep_sumo.core.planner import ROAD_EDGE_TOLERANCE_M  # noqa: E402
from afep_sumo.report.files import write_csv_atomic  # noqa: E402
from afep_sumo.report.stats import wilson_interval  # noqa: E402

RANDOM_TRAFFIC = "random_traffic"
#: The batch directories under --out.
BATCHES = ("families", RANDOM_TRAFFIC)
#: The pooled row of all safety families (random traffic is kept apart: its own goal row).
POOLED = "all_families"
BEGIN = "<!-- safety-study:begin -->"
END = "<!-- safety-study:end -->"
CONTROLLERS = ("afep", "sumo")
COLLISION_EVENTS = ("collision_own", "collision_sumo")

#: Goals of issue 10 (AFEP, or AFEP / SUMO on the same seeds).
GOAL_COMPLETION_RATIO = 0.8
GOAL_SPEED_RATIO = 0.97
GOAL_LIMIT_SHARE = 0.02
GOAL_DURATION_RATIO = 1.3
GOAL_COLLISION_UPPER = 0.004
#: The completion goal applies where SUMO's own model changes lanes in at least this share.
SUMO_CHANGES_LANES = 0.5
#: The paper's steering limit (eq. 18) on the manoeuvre steering, as the study's scenarios use
#: it: the completion within it counts a run whose ``max_abs_steer_manoeuvre_deg`` stays below.
STEER_LIMIT_DEG = PlannerParams().delta_max_deg

AGGREGATE_COLUMNS = (
    "scenario", "controller", "runs", "ok", "failed", "collision_runs", "collision_rate",
    "collision_ci95_lo", "collision_ci95_hi", "lane_change_completion_rate",
    "lane_change_within_steer_limit_rate", "mean_speed_mps",
    "limit_exceeded_share", "limit_exceeded_outside_emergency_share", "emergency_run_share",
    "lc_duration_executed_median_s", "lc_duration_planned_median_s",
    "lc_duration_ratio_median", "min_gap_p05_m", "min_ttc_p05_s",
    "off_road_run_share", "max_road_excursion_m")
COLLISION_COLUMNS = ("scenario", "seed", "controller", "check", "time_s", "other", "run_dir")


# ---------------------------------------------------------------------------------------------
# running


def families(scenarios_dir: Path = REPO / "scenarios") -> list[Path]:
    """The safety family files, sorted by name."""
    return sorted(scenarios_dir.glob("safety_*.toml"))


def run_batches(out: Path, seeds_per_family: int, random_traffic_seeds: int, jobs: int, *,
                resume: bool, files: list[Path], overrides: tuple[str, ...] = ()) -> int:
    """Both batches (families, random traffic) with ``afep-sumo batch`` in a subprocess.

    The subprocess is this Python with this repository first on its path, so it runs the same
    afep_sumo as the script. Returns the worst exit code (0 all ok, 1 some run failed); a
    bad-input exit (2) or an interrupted batch stops the study. ``overrides`` are passed to
    both batches as ``--set KEY=VALUE``.
    """
    exe = [sys.executable, "-c",
           "import sys; from afep_sumo.app.cli import main; sys.exit(main(sys.argv[1:]))"]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    worst = 0
    plan = [("families", [str(f) for f in files], seeds_per_family),
            (RANDOM_TRAFFIC, [str(REPO / "scenarios" / "random_traffic.toml")],
             random_traffic_seeds)]
    for name, scenario_files, n in plan:
        if n <= 0 or not scenario_files:
            continue
        cmd = [*exe, "batch", *scenario_files, "--seeds", f"0:{n}", "--controller",
               ",".join(CONTROLLERS), "--jobs", str(jobs), "--out", str(out / name)]
        for item in overrides:
            cmd += ["--set", item]
        if resume:
            cmd.append("--resume")
        print("+ afep-sumo", " ".join(cmd[3:]), file=sys.stderr, flush=True)
        code = subprocess.call(cmd, env=env)
        if code == 2:
            raise SystemExit(f"safety_study: batch {name} refused its input (exit 2)")
        if code not in (0, 1):
            raise SystemExit(f"safety_study: batch {name} stopped (exit {code})")
        worst = max(worst, code)
    return worst


def load_runs(out: Path) -> pd.DataFrame:
    """runs.csv of the study's batches under ``out`` (``run_dir`` made relative to ``out``)."""
    frames = []
    for path in (out / name / "runs.csv" for name in BATCHES):
        if not path.is_file():
            continue
        frame = pd.read_csv(path, keep_default_na=True, dtype={"error": str, "run_dir": str})
        frame["run_dir"] = [f"{path.parent.name}/{d}" if isinstance(d, str) and d else ""
                            for d in frame["run_dir"]]
        frames.append(frame)
    if not frames:
        raise SystemExit(f"safety_study: no runs.csv under {out}")
    return pd.concat(frames, ignore_index=True, sort=False)


# ---------------------------------------------------------------------------------------------
# aggregation (pure: a runs.csv frame in, tables out)


def _col(frame: pd.DataFrame, name: str) -> pd.Series | None:
    """A numeric column, or None when the runs do not have it (older summaries: absent, or
    empty in every run of the group)."""
    if name not in frame.columns:
        return None
    values = pd.to_numeric(frame[name], errors="coerce")
    return None if values.isna().all() else values


def _share_positive(values: pd.Series | None) -> float:
    """Share of the runs with a value > 0, over the runs that have a value; NaN: none has."""
    if values is None:
        return math.nan
    known = values.dropna()
    return float((known > 0).mean()) if len(known) else math.nan


def _share(mask: pd.Series | None, n: int) -> float:
    return float(mask.sum()) / n if mask is not None and n else math.nan


def _median(values: pd.Series | None) -> float:
    if values is None:
        return math.nan
    v = values.to_numpy(dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else math.nan


def _p05(values: pd.Series | None) -> float:
    if values is None:
        return math.nan
    v = values.to_numpy(dtype=float)
    v = v[np.isfinite(v)]
    return float(np.percentile(v, 5)) if v.size else math.nan


def collided(ok: pd.DataFrame) -> pd.Series:
    """A run collides when the own check or SUMO's reported a contact of the ego."""
    own = _col(ok, "collisions")
    sumo = _col(ok, "collisions_sumo")
    mask = pd.Series(False, index=ok.index)
    for c in (own, sumo):
        if c is not None:
            mask |= c.fillna(0) > 0
    return mask


def summarise(group: pd.DataFrame, scenario: str, controller: str) -> dict[str, Any]:
    """One aggregate row over a group of runs (rates over the ok runs)."""
    ok = group[group["status"] == "ok"]
    n = len(ok)
    crash = collided(ok)
    k = int(crash.sum())
    lo, hi = wilson_interval(k, n)
    changes = _col(ok, "n_lane_changes")
    completed = (changes.fillna(0) >= 1) & ~crash if changes is not None else None
    violations = _col(ok, "limit_violations")  # numbers in every ok run
    outside = _col(ok, "limit_violations_outside_emergency")
    emergencies = _col(ok, "n_emergencies")
    start, end = _col(ok, "lane_change_start_s"), _col(ok, "lane_change_end_s")
    executed = end - start if start is not None and end is not None else None
    planned = _col(ok, "lc_duration_planned_s")
    shortest = _col(ok, "lc_duration_shortest_s")
    ratio = None
    if planned is not None and shortest is not None:
        ratio = planned / shortest.where(shortest > 0)
    mean_speed = _col(ok, "mean_speed_mps")
    steer = _col(ok, "max_abs_steer_manoeuvre_deg")
    within = (completed & (steer <= STEER_LIMIT_DEG + 1e-9)
              if completed is not None and steer is not None else None)
    off_road = _col(ok, "max_road_excursion_m")
    return {
        "scenario": scenario, "controller": controller, "runs": len(group), "ok": n,
        "failed": len(group) - n, "collision_runs": k,
        "collision_rate": k / n if n else math.nan,
        "collision_ci95_lo": lo, "collision_ci95_hi": hi,
        "lane_change_completion_rate": _share(completed, n),
        "lane_change_within_steer_limit_rate": _share(within, n),
        "mean_speed_mps": float(mean_speed.mean()) if mean_speed is not None and n
        else math.nan,
        "limit_exceeded_share": _share_positive(violations),
        "limit_exceeded_outside_emergency_share": _share_positive(outside),
        "emergency_run_share": _share_positive(emergencies),
        "lc_duration_executed_median_s": _median(executed),
        "lc_duration_planned_median_s": _median(planned),
        "lc_duration_ratio_median": _median(ratio),
        "min_gap_p05_m": _p05(_col(ok, "min_gap_m")),
        "min_ttc_p05_s": _p05(_col(ok, "min_ttc_s")),
        # the body over the road's edge by more than the planner's tolerance for it
        "off_road_run_share": _share_positive(off_road - ROAD_EDGE_TOLERANCE_M
                                              if off_road is not None else None),
        "max_road_excursion_m": float(off_road.max()) if off_road is not None
        and off_road.notna().any() else math.nan,
    }


def aggregate(runs: pd.DataFrame) -> pd.DataFrame:
    """Per scenario and controller, then the safety families pooled (``all_families``)."""
    rows = []
    for (scenario, controller), group in runs.groupby(["scenario", "controller"], sort=True):
        rows.append(summarise(group, str(scenario), str(controller)))
    family_runs = runs[runs["scenario"] != RANDOM_TRAFFIC]
    if family_runs["scenario"].nunique() > 1:
        for controller, group in family_runs.groupby("controller", sort=True):
            rows.append(summarise(group, POOLED, str(controller)))
    return pd.DataFrame(rows, columns=list(AGGREGATE_COLUMNS))


def goals(agg: pd.DataFrame) -> pd.DataFrame:
    """The goal figures of issue 10 per scenario (AFEP, AFEP / SUMO); NaN where not measurable.

    Columns: scenario, afep_runs, completion_ratio, speed_ratio, limit_share (outside an
    emergency), duration_ratio, collision_runs, collision_upper; and ``*_ok`` booleans (None
    where the figure is n/a or, for completion, where SUMO changes lanes in fewer than half
    of its runs).
    """
    rows = []
    for scenario, group in agg.groupby("scenario", sort=False):
        by = {r["controller"]: r for _, r in group.iterrows()}
        a, s = by.get("afep"), by.get("sumo")
        if a is None:
            continue
        completion = _ratio(a, s, "lane_change_completion_rate")
        speed = _ratio(a, s, "mean_speed_mps")
        limit, duration = (a["limit_exceeded_outside_emergency_share"],
                           a["lc_duration_ratio_median"])
        applies = s is not None and s["lane_change_completion_rate"] >= SUMO_CHANGES_LANES
        rows.append({
            "scenario": scenario, "afep_runs": int(a["ok"]),
            "completion_ratio": completion, "speed_ratio": speed, "limit_share": limit,
            "duration_ratio": duration, "collision_runs": int(a["collision_runs"]),
            "collision_upper": a["collision_ci95_hi"],
            "completion_ok": _check(completion, lambda x: x >= GOAL_COMPLETION_RATIO)
            if applies else None,
            "speed_ok": _check(speed, lambda x: x >= GOAL_SPEED_RATIO),
            "limit_ok": _check(limit, lambda x: x <= GOAL_LIMIT_SHARE),
            "duration_ok": _check(duration, lambda x: x <= GOAL_DURATION_RATIO),
            "collision_ok": int(a["collision_runs"]) == 0,
            "collision_bound_ok": _check(a["collision_ci95_hi"],
                                         lambda x: x < GOAL_COLLISION_UPPER),
        })
    return pd.DataFrame(rows)


def _ratio(a: pd.Series, s: pd.Series | None, col: str) -> float:
    """AFEP's figure over SUMO's; NaN when SUMO's is missing or not positive."""
    if s is None or not (s[col] > 0):
        return math.nan
    return float(a[col] / s[col])


def _check(value: float, test: Any) -> bool | None:
    return None if not np.isfinite(value) else bool(test(value))


def collision_list(runs: pd.DataFrame, out: Path | None) -> pd.DataFrame:
    """Every collision of every run that collided: time and other vehicle from events.csv.

    A run without a readable events.csv (or without collision events in it) gets one row with
    empty time and other.
    """
    ok = runs[runs["status"] == "ok"]
    hit = ok[collided(ok)]
    rows = []
    for _, run in hit.sort_values(["scenario", "controller", "seed"]).iterrows():
        base = {"scenario": run["scenario"], "seed": int(run["seed"]),
                "controller": run["controller"], "run_dir": run["run_dir"]}
        events = None
        if out is not None and isinstance(run["run_dir"], str) and run["run_dir"]:
            path = out / run["run_dir"] / "events.csv"
            if path.is_file():
                events = pd.read_csv(path)
        found = False
        if events is not None and "event" in events.columns:
            for _, e in events[events["event"].isin(COLLISION_EVENTS)].iterrows():
                rows.append({**base, "check": str(e["event"]).removeprefix("collision_"),
                             "time_s": float(e["time_s"]),
                             "other": "" if pd.isna(e.get("other")) else str(e["other"])})
                found = True
        if not found:
            rows.append({**base, "check": "", "time_s": math.nan, "other": ""})
    return pd.DataFrame(rows, columns=list(COLLISION_COLUMNS))


# ---------------------------------------------------------------------------------------------
# markdown


def _pct(x: float, digits: int = 1) -> str:
    return "n/a" if not np.isfinite(x) else f"{100 * x:.{digits}f} %"


def _num(x: float, fmt: str = ".3g") -> str:
    return "n/a" if not np.isfinite(x) else format(x, fmt)


def _mark(ok: bool | None) -> str:
    return "" if ok is None else (" ✓" if ok else " ✗")


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return (["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            + ["| " + " | ".join(r) + " |" for r in rows])


def markdown_block(agg: pd.DataFrame, goal: pd.DataFrame, crashes: pd.DataFrame,
                   runs: pd.DataFrame, *, label: str, command: str) -> str:
    """The generated part of docs/safety.md (without the markers)."""
    seeds = runs.groupby("scenario")["seed"].nunique().to_dict()
    fam = sorted(s for s in seeds if s != RANDOM_TRAFFIC)
    fam_seeds = sorted({seeds[s] for s in fam})
    lines = [f"*{label}*" if label else "", "",
             f"Seeds: {', '.join(map(str, fam_seeds)) or 0} per family ({len(fam)} families, "
             f"{sum(seeds[s] for s in fam)} family seeds), {seeds.get(RANDOM_TRAFFIC, 0)} of "
             f"`random_traffic`; each seed with both controllers. {len(runs)} runs, "
             f"{int((runs['status'] != 'ok').sum())} not ok. Generated "
             f"{_dt.date.today().isoformat()} by", "", "```", command, "```", ""]
    lines += ["**Per scenario and controller** (rates over the ok runs; collision: own check "
              "or SUMO's; completion: at least one lane change and no collision, and of those "
              f"the runs whose manoeuvre steering never exceeded eq. 18's {STEER_LIMIT_DEG:g} "
              "deg; limits: "
              "eq. 18, any step / outside a recorded emergency; duration: executed "
              "lane change, end - start, and AFEP's planned T / shortest feasible T)", ""]
    rows = []
    for _, r in agg.iterrows():
        rows.append([
            f"`{r['scenario']}`" if r["scenario"] != POOLED else "**all families**",
            r["controller"], str(int(r["ok"])) + (f" (+{int(r['failed'])} failed)"
                                                  if r["failed"] else ""),
            f"{int(r['collision_runs'])} ({_pct(r['collision_ci95_lo'], 2)} - "
            f"{_pct(r['collision_ci95_hi'], 2)})",
            _pct(r["lane_change_completion_rate"]),
            _pct(r["lane_change_within_steer_limit_rate"]), _num(r["mean_speed_mps"], ".2f"),
            f"{_pct(r['limit_exceeded_share'])} / "
            f"{_pct(r['limit_exceeded_outside_emergency_share'])}",
            _pct(r["emergency_run_share"]),
            _num(r["lc_duration_executed_median_s"], ".1f"),
            _num(r["lc_duration_ratio_median"], ".2f"),
            _num(r["min_gap_p05_m"], ".2f"), _num(r["min_ttc_p05_s"], ".2f"),
            f"{_pct(r['off_road_run_share'])} ({_num(r['max_road_excursion_m'], '.2f')})",
        ])
    lines += _table(["scenario", "controller", "ok runs", "collision runs (Wilson 95 %)",
                     "lane change completed",
                     f"completed, manoeuvre steering ≤ {STEER_LIMIT_DEG:g} deg",
                     "mean speed [m/s]",
                     "runs exceeding eq. 18: any / outside emergency", "runs with emergency",
                     "executed LC duration, median [s]", "T / T_shortest, median",
                     "min gap p5 [m]", "min TTC p5 [s]",
                     f"body over the road's edge (> {ROAD_EDGE_TOLERANCE_M:g} m): runs "
                     "(farthest [m])"], rows)
    lines += ["", f"**Goals of issue 10** (AFEP; ratios AFEP / SUMO on the same seeds). "
              f"Completion ≥ {GOAL_COMPLETION_RATIO} where SUMO changes lanes in ≥ "
              f"{_pct(SUMO_CHANGES_LANES, 0)} of its runs (else no mark), mean speed ≥ "
              f"{GOAL_SPEED_RATIO}, runs exceeding an eq. 18 limit outside an emergency ≤ "
              f"{_pct(GOAL_LIMIT_SHARE, 0)}, median T / T_shortest ≤ {GOAL_DURATION_RATIO}, "
              f"collisions 0 with the Wilson upper bound < {_pct(GOAL_COLLISION_UPPER)} (with "
              f"0 collisions that needs ≥ {_runs_for_bound()} runs: the pooled families and "
              f"`random_traffic`). n/a: the runs lack the column.", ""]
    rows = []
    for _, g in goal.iterrows():
        rows.append([
            f"`{g['scenario']}`" if g["scenario"] != POOLED else "**all families**",
            str(g["afep_runs"]),
            _num(g["completion_ratio"], ".2f") + _mark(g["completion_ok"]),
            _num(g["speed_ratio"], ".3f") + _mark(g["speed_ok"]),
            _pct(g["limit_share"]) + _mark(g["limit_ok"]),
            _num(g["duration_ratio"], ".2f") + _mark(g["duration_ok"]),
            str(g["collision_runs"]) + _mark(g["collision_ok"]),
            _pct(g["collision_upper"], 2) + _mark(g["collision_bound_ok"]),
        ])
    lines += _table(["scenario", "AFEP runs", "completion AFEP/SUMO (≥ 0.8)",
                     "mean speed AFEP/SUMO (≥ 0.97)", "eq. 18 exceeded outside emergency "
                     "(≤ 2 %)", "T / T_shortest (≤ 1.3)", "collision runs (0)",
                     "Wilson upper (< 0.4 %)"], rows)
    lines += ["", "**Collision runs** (every collision event of every run that collided; "
              "`check`: `own` = the product's geometric check, `sumo` = SUMO's)", ""]
    if crashes.empty:
        lines.append("None.")
    else:
        lines += _table(["scenario", "seed", "controller", "check", "time [s]", "other",
                         "run"],
                        [[f"`{c['scenario']}`", str(c["seed"]), c["controller"],
                          c["check"] or "?", _num(c["time_s"], ".1f"), c["other"] or "?",
                          f"`{c['run_dir']}`"] for _, c in crashes.iterrows()])
    bad = runs[runs["status"] != "ok"]
    lines += ["", "**Runs not ok**", ""]
    if bad.empty:
        lines.append("None.")
    else:
        lines += _table(["scenario", "seed", "controller", "status", "error"],
                        [[f"`{b['scenario']}`", str(int(b["seed"])), b["controller"],
                          b["status"], str(b["error"]).replace("|", "/")[:200]]
                         for _, b in bad.sort_values(["scenario", "controller", "seed"])
                         .iterrows()])
    return "\n".join(lines).strip("\n")


def _runs_for_bound(upper: float = GOAL_COLLISION_UPPER) -> int:
    """Fewest runs with 0 collisions whose Wilson 95 % upper bound is below ``upper``."""
    n = 1
    while wilson_interval(0, n)[1] >= upper:
        n += 1
    return n


def replace_block(text: str, block: str) -> str:
    """``text`` with the part between BEGIN and END replaced by ``block``."""
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise ValueError(f"expected one {BEGIN} ... {END} pair")
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    return f"{head}{BEGIN}\n{block}\n{END}{tail}"


# ---------------------------------------------------------------------------------------------


def report(out: Path, *, label: str, command: str, aggregate_csv: Path,
           collisions_csv: Path, docs: Path | None) -> tuple[pd.DataFrame, pd.DataFrame, str]:
    """Aggregate the runs under ``out``; write the CSVs and the docs block. Returns them."""
    runs = load_runs(out)
    agg = aggregate(runs)
    goal = goals(agg)
    crashes = collision_list(runs, out)
    block = markdown_block(agg, goal, crashes, runs, label=label, command=command)
    write_csv_atomic(aggregate_csv, agg)
    write_csv_atomic(collisions_csv, crashes)
    if docs is not None:
        docs.write_text(replace_block(docs.read_text(encoding="utf-8"), block),
                        encoding="utf-8")
    return agg, goal, block


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds-per-family", type=int, default=170, metavar="N",
                    help="seeds 0:N of every scenarios/safety_*.toml (170)")
    ap.add_argument("--random-traffic-seeds", type=int, default=1000, metavar="N",
                    help="seeds 0:N of scenarios/random_traffic.toml (1000)")
    ap.add_argument("--jobs", type=int, default=2, help="batch worker processes (2)")
    ap.add_argument("--out", type=Path, default=REPO / "results" / "safety",
                    help="batch directories, outside git (results/safety)")
    ap.add_argument("--families", default="",
                    help="comma-separated family names (safety_dense,...; default: all)")
    ap.add_argument("--resume", action="store_true", help="keep finished runs in --out")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="a scenario override passed to both batches (repeatable; e.g. "
                         "simulation.duration_s=10 for a quick trial, not for the study)")
    ap.add_argument("--no-run", action="store_true", help="only aggregate an existing --out")
    ap.add_argument("--label", default="",
                    help="a line shown above the generated tables (e.g. 'Trial run')")
    ap.add_argument("--aggregate-csv", type=Path,
                    default=REPO / "results" / "reference" / "safety_aggregate.csv")
    ap.add_argument("--collisions-csv", type=Path,
                    default=REPO / "results" / "reference" / "safety_collisions.csv")
    ap.add_argument("--docs", type=Path, default=REPO / "docs" / "safety.md",
                    help="markdown file with the generated block (docs/safety.md)")
    ap.add_argument("--no-docs", action="store_true", help="do not touch the markdown file")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.seeds_per_family < 0 or args.random_traffic_seeds < 0 or args.jobs < 1:
        print("safety_study: seed counts must be >= 0 and --jobs >= 1", file=sys.stderr)
        return 2
    files = families()
    if args.families:
        wanted = [w.strip() for w in args.families.split(",") if w.strip()]
        known = {f.stem: f for f in files}
        unknown = [w for w in wanted if w not in known]
        if unknown:
            print(f"safety_study: --families: no scenarios/{unknown[0]}.toml (known: "
                  f"{', '.join(known)})", file=sys.stderr)
            return 2
        files = [known[w] for w in wanted]
    code = 0
    if not args.no_run:
        code = run_batches(args.out, args.seeds_per_family, args.random_traffic_seeds,
                           args.jobs, resume=args.resume, files=files,
                           overrides=tuple(args.overrides))
    shown = ["benchmarks/safety_study.py", "--seeds-per-family", str(args.seeds_per_family),
             "--random-traffic-seeds", str(args.random_traffic_seeds), "--jobs", str(args.jobs)]
    if args.families:
        shown += ["--families", args.families]
    for item in args.overrides:
        shown += ["--set", item]
    _, _, block = report(args.out, label=args.label, command=" ".join(shown),
                         aggregate_csv=args.aggregate_csv, collisions_csv=args.collisions_csv,
                         docs=None if args.no_docs else args.docs)
    print(block)
    return code


if __name__ == "__main__":
    sys.exit(main())
