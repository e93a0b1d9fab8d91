"""Show that two checkouts drive alike: Cases 1-3 and a random-traffic batch, file by file.

Runs, with each of two checkouts (git refs, checked out into temporary ``git worktree``s, or
two directories), ``afep-sumo run`` on ``scenarios/case1.toml`` .. ``case3.toml`` (both
controllers) and ``afep-sumo batch scenarios/random_traffic.toml --seeds 0:N`` (both
controllers, with traces), then compares every run's ``trace.csv``, ``events.csv`` and
``summary.csv`` cell by cell. The columns that measure wall-clock time (``TIMING_COLUMNS``:
they differ between two runs of one checkout) are left out of the comparison and listed apart.
Exit code 0 when everything else is identical, 1 otherwise.

    .venv/bin/python benchmarks/compare_behaviour.py --base main --head HEAD
    .venv/bin/python benchmarks/compare_behaviour.py --base-path /work/main --head-path .

Each checkout runs with its own code (``PYTHONPATH`` set to the checkout) and the scenarios
and networks of the head checkout, so that only the code differs.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: The report files compared in every run directory.
FILES = ("trace.csv", "events.csv", "summary.csv")
#: Columns that measure wall-clock time (plan and controller step times, the run's wall time
#: and the real-time factor made from it): two runs of one checkout differ there.
TIMING_COLUMNS = frozenset({"plan_time_median_ms", "plan_time_max_ms", "wall_time_s",
                            "real_time_factor", "controller_step_median_us"})
CASES = ("case1", "case2", "case3")
CONTROLLERS = ("afep", "sumo")


@contextmanager
def checkout(ref: str | None, path: Path | None, label: str) -> Iterator[Path]:
    """A directory holding the checkout: ``path`` itself, or a temporary worktree of ``ref``."""
    if path is not None:
        yield path.resolve()
        return
    tmp = Path(tempfile.mkdtemp(prefix=f"compare-{label}-"))
    tree = tmp / "tree"
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), str(ref)],
                   check=True, capture_output=True, text=True)
    try:
        yield tree
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)],
                       check=False, capture_output=True)
        subprocess.run(["rm", "-rf", str(tmp)], check=False)


def cli(tree: Path) -> list[str]:
    """The checkout's command line (the entry point moved to ``afep_sumo.app.cli``)."""
    module = "afep_sumo.app.cli" if (tree / "afep_sumo" / "app" / "cli.py").is_file() \
        else "afep_sumo.cli"
    return [sys.executable, "-m", module]


def run_all(tree: Path, out: Path, scenarios: Path, seeds: int, jobs: int) -> float:
    """Every run of the comparison with ``tree``'s code into ``out``; wall time [s]."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    t0 = time.perf_counter()
    for case in CASES:
        for controller in CONTROLLERS:
            subprocess.run([*cli(tree), "run", str(scenarios / f"{case}.toml"), "--quiet",
                            "--controller", controller, "--out", str(out / case / controller)],
                           check=True, env=env, cwd=tree)
    subprocess.run([*cli(tree), "batch", str(scenarios / "random_traffic.toml"),
                    "--seeds", f"0:{seeds}", "--jobs", str(jobs), "--quiet",
                    "--controller", ",".join(CONTROLLERS), "--outputs", "trace,ssm",
                    "--out", str(out / "random_traffic")], check=True, env=env, cwd=tree)
    return time.perf_counter() - t0


def read_rows(path: Path) -> list[dict[str, str]]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", newline="", encoding="utf-8") as fh:  # type: ignore[operator]
        return list(csv.DictReader(fh))


def compare_file(a: Path, b: Path) -> tuple[list[str], set[str]]:
    """(the differences outside the timing columns, the timing columns that differ)."""
    rows_a, rows_b = read_rows(a), read_rows(b)
    problems: list[str] = []
    timing: set[str] = set()
    if len(rows_a) != len(rows_b):
        problems.append(f"{len(rows_a)} rows vs {len(rows_b)}")
    cols_a = list(rows_a[0]) if rows_a else []
    cols_b = list(rows_b[0]) if rows_b else []
    if cols_a != cols_b:
        problems.append(f"columns differ: {sorted(set(cols_a) ^ set(cols_b))}")
    for k, (ra, rb) in enumerate(zip(rows_a, rows_b, strict=False)):
        for col in cols_a:
            if ra.get(col) != rb.get(col):
                if col in TIMING_COLUMNS:
                    timing.add(col)
                elif len(problems) < 5:
                    problems.append(f"row {k + 1} {col}: {ra.get(col)!r} vs {rb.get(col)!r}")
                else:
                    problems.append("...")
                    return problems, timing
    return problems, timing


def run_dirs(root: Path) -> list[Path]:
    return sorted(p.parent for p in root.rglob("summary.csv"))


def compare(base: Path, head: Path) -> int:
    dirs_a = [d.relative_to(base) for d in run_dirs(base)]
    dirs_b = [d.relative_to(head) for d in run_dirs(head)]
    failures = 0
    if dirs_a != dirs_b:
        print(f"run directories differ: {sorted(set(map(str, dirs_a)) ^ set(map(str, dirs_b)))}")
        failures += 1
    timing: set[str] = set()
    files = rows = 0
    for rel in dirs_a:
        for name in FILES:
            fa, fb = base / rel / name, head / rel / name
            if not fa.is_file() and not fb.is_file():
                continue
            if not (fa.is_file() and fb.is_file()):
                print(f"{rel}/{name}: only in one checkout")
                failures += 1
                continue
            problems, diff_timing = compare_file(fa, fb)
            timing |= diff_timing
            files += 1
            rows += len(read_rows(fa))
            if problems:
                failures += 1
                print(f"{rel}/{name}: DIFFERENT: " + "; ".join(problems))
    print(f"compared {len(dirs_a)} run directories, {files} files, {rows} rows")
    print(f"timing columns left out (they differed): {', '.join(sorted(timing)) or 'none'}")
    print("IDENTICAL" if failures == 0 else f"{failures} files differ")
    return 0 if failures == 0 else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--base", default="main", help="git ref of the first checkout (default main)")
    p.add_argument("--head", default="HEAD", help="git ref of the second (default HEAD)")
    p.add_argument("--base-path", type=Path, help="a directory instead of --base")
    p.add_argument("--head-path", type=Path, help="a directory instead of --head")
    p.add_argument("--seeds", type=int, default=20, help="random_traffic seeds (default 20)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=None,
                   help="keep the runs here (default: a temporary directory)")
    args = p.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="compare-behaviour-"))
    with checkout(args.base, args.base_path, "base") as base, \
            checkout(args.head, args.head_path, "head") as head:
        scenarios = head / "scenarios"
        for label, tree in (("base", base), ("head", head)):
            wall = run_all(tree, out / label, scenarios, args.seeds, args.jobs)
            print(f"{label}: {tree} ({wall:.0f} s)")
        return compare(out / "base", out / "head")


if __name__ == "__main__":
    sys.exit(main())
