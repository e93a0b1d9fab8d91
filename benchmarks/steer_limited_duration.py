"""The shortest lane change the paper's steering limit allows, from a given start speed, with and
without speeding up during it (docs/safety.md, "Why AFEP changes lanes less often").

The planner's lateral motion is a quintic in time over the whole change (eqs. 15-17: from the
lane centre to the next, 3 m, at rest laterally at both ends), its speed a smooth quintic ramp
from the start speed to the end speed (the planner's ramp with no delay). The path's curvature
in the road frame is ``kappa = (v d_ddot - d_dot a) / (v^2 + d_dot^2)^1.5`` (the road's own
curvature left out: the limit is on the manoeuvre steering), and eq. 18's
steering limit is ``|kappa| <= tan(delta_max) / wheelbase``. For each start and end speed the
script finds the shortest duration (0.05 s steps) whose peak |kappa| is within the limit::

    .venv/bin/python benchmarks/steer_limited_duration.py [--width 3.0]

The lateral quintic in time puts the path's curvature peak early in the change, where an ego
that speeds up is still slow: speeding up shortens a change from a crawl only a little.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from afep_sumo.core.params import PlannerParams


def peak_curvature(v0: float, v1: float, duration: float, width: float,
                   n: int = 2001) -> tuple[float, float]:
    """Peak |kappa| [1/m] of the lane change and the distance it travels [m]."""
    tau = np.linspace(0.0, 1.0, n)
    step = 10 * tau**3 - 15 * tau**4 + 6 * tau**5  # the quintic smooth step, 0 -> 1
    step_1 = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration
    step_2 = (60 * tau - 180 * tau**2 + 120 * tau**3) / duration**2
    d_dot, d_ddot = width * step_1, width * step_2
    v = v0 + (v1 - v0) * step
    a = (v1 - v0) * step_1
    kappa = (v * d_ddot - d_dot * a) / (v * v + d_dot * d_dot) ** 1.5
    travel = float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(tau)) * duration)
    return float(np.abs(kappa).max()), travel


def shortest_duration(v0: float, v1: float, width: float, kappa_max: float,
                      t_max: float = 60.0) -> tuple[float, float] | None:
    """(duration [s], travel [m]) of the shortest change within the limit, or None."""
    for duration in np.arange(0.5, t_max, 0.05):
        kappa, travel = peak_curvature(v0, v1, float(duration), width)
        if kappa <= kappa_max:
            return float(duration), travel
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--width", type=float, default=3.0, help="lateral shift [m] (a lane)")
    args = ap.parse_args()
    p = PlannerParams()
    kappa_max = math.tan(math.radians(p.delta_max_deg)) / p.wheelbase_m
    print(f"steering limit {p.delta_max_deg} deg, wheelbase {p.wheelbase_m} m: "
          f"|kappa| <= {kappa_max:.5f} 1/m; a {args.width} m shift")
    print("| start speed [m/s] | end speed [m/s] | shortest duration [s] | travel [m] |")
    print("|---|---|---|---|")
    for v0 in (1.65, 2.5, 3.5, 5.0):
        for v1 in sorted({v0, 4.0, 8.0}):
            if v1 < v0:
                continue
            best = shortest_duration(v0, v1, args.width, kappa_max)
            cells = (f"{best[0]:.1f} | {best[1]:.1f}" if best else "none below 60 s | -")
            print(f"| {v0:g} | {v1:g} | {cells} |")


if __name__ == "__main__":
    main()
