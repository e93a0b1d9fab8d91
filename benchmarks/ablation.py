"""What each of issue 10's rules does, on the final code: AFEP batches with one
rule switched (``--set``) against the defaults, on the same seeds.

Run: ``.venv/bin/python benchmarks/ablation.py [--scenario random_traffic[,safety_vans,...]]
[--seeds 0:100] [--jobs 2] [--out results/ablation] [--variants "name,name"] [--resume]``.
Prints one markdown row per variant: runs, collision runs, runs with a completed lane change (and no
collision), runs with an emergency return, mean speed; the last row is SUMO's own model driving
the ego on the same seeds. Several scenarios (comma-separated) are pooled: each variant runs
every one of them on the same seeds. The figures in docs/paper_mapping.md come from it.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
CLI = Path(sys.executable).with_name("afep-sumo")

#: name -> the ``--set`` overrides of that variant (AFEP)
VARIANTS: dict[str, tuple[str, ...]] = {
    "defaults": (),
    "no planning buffer": ("planner.plan_gap_buffer_m=0", "planner.plan_gap_growth_mps=0"),
    "no pull-out prediction": ("planner.merging_accel_mps2=0",),
    "run-up on (25 m)": ("planner.run_up_max_m=25",),
    "run-up on (6 m)": ("planner.run_up_max_m=6",),
    "run-up on (3 m)": ("planner.run_up_max_m=3",),
    "no reconsider": ("planner.reconsider_gain_mps=0",),
    "no rear car-follower prediction": ("planner.rear_follow_decel_mps2=0",),
    "no courtesy (a signalling car is a leader)": ("planner.merge_yield_decel_mps2=0",),
    "courtesy without a time limit": ("planner.merge_yield_max_s=3600",),
    "courtesy 2 s": ("planner.merge_yield_max_s=2",),  # the default since the eleventh landing
    "courtesy 4 s": ("planner.merge_yield_max_s=4",),  # the tenth landing's default
    "courtesy 8 s": ("planner.merge_yield_max_s=8",),
    "plain IDM (no ACC blend)": ("planner.idm_coolness=0",),
    "lane keeping accelerates at 2.0 m/s^2": ("planner.idm_accel_mps2=2.0",),
    "IDM instead of IDM+": ("planner.idm_form=idm",),
    "time gap 1.2 s": ("planner.idm_time_gap_s=1.2",),
    "arc-length lateral profile": ("planner.lateral_profile=arc",),  # experimental, numpy
    # not the paper's limit: how much of the gap to SUMO's model the 2 deg steering limit makes
    "steering limit 4 deg": ("planner.delta_max_deg=4",),
    "steering limit 8 deg": ("planner.delta_max_deg=8",),
}
#: the reference row: SUMO's own model driving the ego on the same seeds
SUMO_ROW = "SUMO's model"


def summarise(batch_dirs: Path | list[Path], controller: str = "afep") -> dict[str, float]:
    dirs = [batch_dirs] if isinstance(batch_dirs, Path) else batch_dirs
    rows = [pd.read_csv(f) for d in dirs
            for f in sorted(d.glob(f"runs/*/{controller}/seed_*/summary.csv"))]
    s = pd.concat(rows, ignore_index=True)
    collided = (s["collisions"] > 0) | (s["collisions_sumo"] > 0)
    return {"runs": len(s), "collision runs": int(collided.sum()),
            "completed": float(((s["n_lane_changes"] >= 1) & ~collided).mean()),
            "emergency runs": float((s["n_emergencies"] > 0).mean()),
            "mean speed [m/s]": float(s["mean_speed_mps"].mean())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="random_traffic")
    ap.add_argument("--seeds", default="0:100")
    ap.add_argument("--jobs", default="2")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "ablation")
    ap.add_argument("--variants", default="",
                    help="comma-separated variant names to run (default: all; the defaults' "
                         "and SUMO's rows always)")
    ap.add_argument("--resume", action="store_true",
                    help="keep the runs a previous call left in --out (same code only)")
    args = ap.parse_args(argv)
    wanted = {v.strip() for v in args.variants.split(",") if v.strip()}
    unknown = wanted - set(VARIANTS)
    if unknown:
        ap.error(f"--variants: unknown {', '.join(sorted(unknown))}; known: "
                 + ", ".join(VARIANTS))
    scenarios = [name.strip() for name in args.scenario.split(",") if name.strip()]
    print(f"`{', '.join(scenarios)}`, seeds {args.seeds}\n")
    print("| variant | runs | collision runs | completed | emergency runs | mean speed [m/s] |")
    print("|---|---|---|---|---|---|")
    rows = [(name, "afep", sets) for name, sets in VARIANTS.items()
            if not wanted or name in wanted or name == "defaults"] + [(SUMO_ROW, "sumo", ())]
    for name, controller, sets in rows:
        slug = name.replace(" ", "_").replace("(", "").replace(")", "").replace("'", "")
        outs = [args.out / scenario / slug for scenario in scenarios]
        for scenario, out in zip(scenarios, outs, strict=True):
            cmd = [str(CLI), "batch", str(ROOT / "scenarios" / f"{scenario}.toml"),
                   "--seeds", args.seeds, "--jobs", args.jobs, "--out", str(out), "--quiet",
                   "--controller", controller]
            for s in sets:
                cmd += ["--set", s]
            if args.resume:
                cmd.append("--resume")
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        r = summarise(outs, controller)
        print(f"| {name} | {r['runs']} | {r['collision runs']} | {r['completed']:.2f} | "
              f"{r['emergency runs']:.2f} | {r['mean speed [m/s]']:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
