"""The numerical core imports and works with no SUMO: libsumo, traci and sumolib blocked."""

from __future__ import annotations

import subprocess
import sys
import textwrap

CORE = ("frenet", "fields", "trigger", "quintic", "dynamics", "ipso", "planner", "safety",
        "params", "scene", "ipso_kernel")


def test_core_imports_and_plans_with_sumo_blocked() -> None:
    code = textwrap.dedent(f"""
        import sys
        for name in ("libsumo", "traci", "sumolib", "sumo"):
            sys.modules[name] = None  # any import of them now raises ImportError
        import importlib
        for module in {CORE!r}:
            importlib.import_module("afep_sumo.core." + module)
        import numpy as np
        from afep_sumo.core.frenet import ReferencePath
        from afep_sumo.core.params import PlannerParams
        from afep_sumo.core.planner import keep_lane_plan
        from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState
        path = ReferencePath.circle(68.5)
        s, d = path.to_frenet(np.array([[0.0, 65.5]]))
        x, y = path.to_global(s, d)[0]
        ego = Agent(VehicleState(x, y, np.pi, 5.0, 0.0, 0.0, 0.0),
                    FrenetState(float(s[0]), float(d[0]), 5.0, 0.0), 1, "SV")
        road = RoadInfo(path.length, True, 68.5, (0.0, 3.0), 3.0, path.length)
        scene = Scene(0.0, ego, None, None, {{0: None}}, {{0: None}}, road, 1 / 68.5)
        plan = keep_lane_plan(scene, path, PlannerParams())
        assert np.all(np.isfinite(plan.trajectory.x))
        print("ok", sorted(m for m in sys.modules if m.split(".")[0] in
                           ("libsumo", "traci", "sumolib") and sys.modules[m] is not None))
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok []"


def test_importing_the_package_starts_nothing() -> None:
    code = ("import sys, afep_sumo, afep_sumo.core.planner; "
            "print(sorted(m for m in ('libsumo', 'traci', 'sumolib') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
