"""How many seeds of a randomised scenario fail to sample (no free place for an HDV).

    .venv/bin/python benchmarks/placement_failures.py safety_dense random_traffic [--seeds 5000]

Prints, per scenario of ``scenarios/``, the number of seeds in ``0:N`` whose sampling raises
``PlacementError`` and the first of them (docs/batch.md, "Placement").
"""

from __future__ import annotations

import argparse
from pathlib import Path

from afep_sumo.scenario.config import load_scenario
from afep_sumo.scenario.randomize import PlacementError, sample_scenario
from afep_sumo.sim.road import load_road

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def failing_seeds(name: str, n_seeds: int) -> list[int]:
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    radii = tuple(float(r) for r in load_road(scenario.network).lane_radii_m)
    failed = []
    for seed in range(n_seeds):
        try:
            sample_scenario(scenario, seed, radii)
        except PlacementError:
            failed.append(seed)
    return failed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenarios", nargs="+", help="scenario names in scenarios/")
    ap.add_argument("--seeds", type=int, default=5000, help="seeds 0:N (default 5000)")
    args = ap.parse_args()
    for name in args.scenarios:
        failed = failing_seeds(name, args.seeds)
        print(f"{name}: {len(failed)} of {args.seeds} seeds fail to sample; first: {failed[:10]}")


if __name__ == "__main__":
    main()
