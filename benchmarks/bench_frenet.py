"""Benchmark of the Frenet frame (eqs. 5-8) on the 67 m ring.

The path: :class:`ReferencePath` through a polyline with a point every 1 degree on a circle of
radius 67 m (closed). The queries: 100 random points with |d| <= 4 m. Timed (single calls):

- ``to_frenet``: 100 points global -> Frenet (eq. 5); target median <= 50 us;
- ``baseline_loop_minimize_scalar``: the naive way, a Python loop over the points, each with a
  brute-force nearest dense sample and ``scipy.optimize.minimize_scalar`` (bounded) on the
  squared distance to the spline;
- ``baseline_bruteforce_vectorised``: a (100, K) distance matrix to all K dense samples and an
  argmin (no refinement, so only to within half a sample spacing);
- ``kdtree_query_only``: a ``cKDTree.query`` of the 100 points on the dense samples (the search
  the look-up grid replaces);
- ``to_global``: 100 points Frenet -> global (eq. 7);
- ``global_to_frenet_state`` / ``frenet_to_global_state``: the state transforms (eqs. 6, 8).

Run: ``.venv/bin/python benchmarks/bench_frenet.py [--repeats N]``. Writes
``benchmarks/results/frenet.json``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.spatial import cKDTree

from afep_sumo.core.frenet import ReferencePath

R = 67.0
N_POINTS = 100
TARGET_TO_FRENET_US = 50.0


def make_ring() -> ReferencePath:
    a = np.deg2rad(np.arange(0.0, 360.0, 1.0))
    return ReferencePath(np.column_stack([R * np.cos(a), R * np.sin(a)]), closed=True)


def make_queries(rng: np.random.Generator) -> np.ndarray:
    theta = rng.uniform(0.0, 2 * np.pi, N_POINTS)
    r = R - rng.uniform(-4.0, 4.0, N_POINTS)
    return np.column_stack([r * np.cos(theta), r * np.sin(theta)])


def naive_to_frenet(path: ReferencePath, samples: np.ndarray, s_samples: np.ndarray,
                    xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per point: nearest dense sample by brute force, then minimize_scalar on the spline."""
    h = s_samples[1] - s_samples[0]
    s_out = np.empty(len(xy))
    d_out = np.empty(len(xy))
    for k, q in enumerate(xy):
        j = int(np.argmin(((samples - q) ** 2).sum(axis=1)))
        res = minimize_scalar(
            lambda s, q=q: float(((path.position(s)[0] - q) ** 2).sum()),
            bounds=(s_samples[j] - h, s_samples[j] + h), method="bounded",
            options={"xatol": 1e-9},
        )
        s = float(res.x) % path.length
        p = path.position(s)[0]
        psi = path.heading(s)[0]
        s_out[k] = s
        d_out[k] = -(q[0] - p[0]) * np.sin(psi) + (q[1] - p[1]) * np.cos(psi)
    return s_out, d_out


def bruteforce_vectorised(samples: np.ndarray, s_samples: np.ndarray,
                          xy: np.ndarray) -> np.ndarray:
    dist2 = ((xy[:, None, :] - samples[None, :, :]) ** 2).sum(axis=-1)
    return s_samples[np.argmin(dist2, axis=1)]


def time_interleaved(fns: dict[str, tuple[Callable[[], object], int]],
                     rounds: int = 10) -> dict[str, dict[str, float]]:
    """Single-call times [us] per function: median and quartiles.

    The calls are spread over ``rounds`` rounds, each timing every function in turn, so a
    drift of the (shared, virtual) machine's speed affects all of them alike.
    """
    times: dict[str, list[float]] = {name: [] for name in fns}
    for fn, _ in fns.values():  # warm-up
        fn()
        fn()
    for _ in range(rounds):
        for name, (fn, repeats) in fns.items():
            per_round = max(1, repeats // rounds)
            for _ in range(per_round):
                t0 = time.perf_counter_ns()
                fn()
                times[name].append((time.perf_counter_ns() - t0) / 1e3)
    out = {}
    for name, ts in times.items():
        q1, med, q3 = statistics.quantiles(ts, n=4)
        out[name] = {"median_us": med, "q1_us": q1, "q3_us": q3, "repeats": len(ts)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5000, help="calls per timed function")
    ap.add_argument("--baseline-repeats", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path,
                    default=Path(__file__).resolve().parent / "results" / "frenet.json")
    ns = ap.parse_args(argv)
    rng = np.random.default_rng(ns.seed)

    t0 = time.perf_counter()
    path = make_ring()
    build_ms = (time.perf_counter() - t0) * 1e3
    xy = make_queries(rng)
    # the dense samples of the baselines: as many as the path's own table (0.25 m apart)
    s_samples = np.linspace(0.0, path.length, int(np.ceil(path.length / 0.25)), endpoint=False)
    samples = path.position(s_samples)
    tree = cKDTree(samples)

    # Same answers (the naive one is the accuracy reference).
    s, d = path.to_frenet(xy)
    s_ref, d_ref = naive_to_frenet(path, samples, s_samples, xy)
    ds = np.abs((s - s_ref + path.length / 2) % path.length - path.length / 2)
    agree = {"max_abs_ds_m": float(ds.max()), "max_abs_dd_m": float(np.abs(d - d_ref).max()),
             "round_trip_max_m": float(np.abs(path.to_global(s, d) - xy).max())}
    if max(agree.values()) > 1e-6:
        raise SystemExit(f"to_frenet disagrees with the naive reference: {agree}")
    state = (s, d, np.full(N_POINTS, 5.0), np.full(N_POINTS, 0.3), np.full(N_POINTS, 0.5),
             np.full(N_POINTS, -0.1))
    g_state = path.frenet_to_global_state(*state)

    results = time_interleaved({
        "to_frenet": (lambda: path.to_frenet(xy), ns.repeats),
        "baseline_loop_minimize_scalar": (
            lambda: naive_to_frenet(path, samples, s_samples, xy), ns.baseline_repeats),
        "baseline_bruteforce_vectorised": (
            lambda: bruteforce_vectorised(samples, s_samples, xy), max(200, ns.repeats // 10)),
        "kdtree_query_only": (lambda: tree.query(xy), ns.repeats),
        "to_global": (lambda: path.to_global(s, d), ns.repeats),
        "global_to_frenet_state": (lambda: path.global_to_frenet_state(*g_state), ns.repeats),
        "frenet_to_global_state": (lambda: path.frenet_to_global_state(*state), ns.repeats),
    })
    med = {k: v["median_us"] for k, v in results.items()}
    report = {
        "benchmark": "frenet",
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpu_count": os.cpu_count()},
        "setup": {"radius_m": R, "polyline_step_deg": 1.0, "n_points": N_POINTS,
                  "d_max_m": 4.0, "seed": ns.seed, "path_build_ms": build_ms,
                  "path": repr(path)},
        "target_to_frenet_median_us": TARGET_TO_FRENET_US,
        "results": results,
        "speedup_to_frenet_vs_loop_minimize_scalar":
            med["baseline_loop_minimize_scalar"] / med["to_frenet"],
        "speedup_to_frenet_vs_bruteforce_vectorised":
            med["baseline_bruteforce_vectorised"] / med["to_frenet"],
        "speedup_to_frenet_vs_kdtree_query_only": med["kdtree_query_only"] / med["to_frenet"],
        "agreement_with_naive": agree,
    }
    ns.out.parent.mkdir(parents=True, exist_ok=True)
    ns.out.write_text(json.dumps(report, indent=2) + "\n")
    for k, v in results.items():
        print(f"{k:32s} median {v['median_us']:10.1f} us  "
              f"(q1 {v['q1_us']:.1f}, q3 {v['q3_us']:.1f}, n={v['repeats']})")
    print(f"to_frenet target <= {TARGET_TO_FRENET_US:.0f} us: "
          f"{'met' if med['to_frenet'] <= TARGET_TO_FRENET_US else 'NOT met'}")
    print(f"speed-up vs loop + minimize_scalar: "
          f"{report['speedup_to_frenet_vs_loop_minimize_scalar']:.0f}x; "
          f"vs vectorised brute force: {report['speedup_to_frenet_vs_bruteforce_vectorised']:.1f}x")
    print(f"agreement with the naive reference: {agree}")
    print(f"wrote {ns.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
