"""Mutation testing of the safety-critical code: planted changes and generated mutants.

Usage (from the repository root; ``make mutate`` runs the second form over every module)::

    python tests/mutation.py planted [NAME ...]           # issue 12's planted changes
    python tests/mutation.py mutants [MODULE ...] [--max N] [--report FILE] [--rerun FILE]
                                     [--guards TEST ...]

Both work on a copy of the repository in a temporary directory, so the working tree is never
touched. Each change is applied to the copy, the tests that guard that module run
(``pytest -x``), and the change is reverted. A change is *killed* when a test fails or the run
times out, *survived* when the tests pass. A forked child runs each pytest session, so numpy,
scipy, pandas and pytest are imported once; the package itself is imported fresh every time.

Generated mutants (one per site): comparison operators (``<`` <-> ``<=``, ``>`` <-> ``>=``,
``==`` <-> ``!=``), arithmetic (``+`` <-> ``-``, ``*`` <-> ``/``), ``and`` <-> ``or``, a removed
unary minus, ``True`` <-> ``False``, and numbers (an int ``n`` -> ``n + 1``, a float ``x`` ->
``2x``, ``0.0`` -> ``1.0``). Docstrings, strings, annotations and the arguments of ``raise``
are left alone.
"""

from __future__ import annotations

import argparse
import ast
import os
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: module -> the tests that guard it (the fast ones; SUMO tests where the path needs SUMO)
GUARDS: dict[str, tuple[str, ...]] = {
    "afep_sumo/core/safety.py": ("tests/core/test_safety.py", "tests/test_collision.py"),
    "afep_sumo/core/ipso.py": ("tests/core/test_ipso.py",),
    "afep_sumo/core/trigger.py": ("tests/core/test_trigger.py",),
    "afep_sumo/core/quintic.py": ("tests/core/test_quintic.py", "tests/core/test_planner.py"),
    "afep_sumo/core/dynamics.py": ("tests/core/test_dynamics.py", "tests/core/test_planner.py"),
    "afep_sumo/core/frenet.py": ("tests/core/test_frenet.py",),
    "afep_sumo/core/fields.py": ("tests/core/test_fields.py", "tests/core/test_trigger.py",
                                 "tests/core/test_interaction.py"),
    "afep_sumo/core/planner.py": ("tests/core/test_planner.py", "tests/core/test_planner_dense.py",
                                  "tests/core/test_interaction.py",
                                  "tests/core/test_car_following.py",
                                  "tests/core/test_curvature_table.py",
                                  "tests/core/test_planner_rows.py",
                                  "tests/core/test_planner_arc.py"),
    "afep_sumo/report/metrics.py": ("tests/test_metrics.py", "tests/test_collision.py"),
    "afep_sumo/control/afep.py": ("tests/test_controller_interaction.py",
                                  "tests/test_controller.py"),
    "afep_sumo/core/scene.py": ("tests/core/test_scene.py",
                                "tests/test_controller_interaction.py"),
}


@dataclass(frozen=True)
class Change:
    name: str
    path: str
    old: str
    new: str
    count: int = 1  # occurrences of ``old`` to replace (0: all)
    whole: bool = False  # ``new`` is the whole mutated file (generated mutants)

    def apply(self, text: str) -> str:
        if self.whole:
            return self.new
        if self.old not in text:
            raise LookupError(f"{self.name}: the code to change is not in {self.path}")
        return text.replace(self.old, self.new) if self.count == 0 else text.replace(
            self.old, self.new, self.count)


#: Issue 12's planted changes (plus the collision-reporting ones no test ran before).
PLANTED: tuple[Change, ...] = (
    Change("overlap always False", "afep_sumo/core/safety.py",
           "    return ~separated", "    return np.zeros_like(separated)"),
    Change("overlap threshold halved", "afep_sumo/core/safety.py",
           "separated |= dist > ra + rb", "separated |= dist > 0.5 * (ra + rb)"),
    Change("TTC lateral-sharing threshold halved", "afep_sumo/core/safety.py",
           "lateral = np.abs(dd) < 0.5 *", "lateral = np.abs(dd) < 0.25 *"),
    Change("TTC doubled", "afep_sumo/core/safety.py",
           "gap / closing, np.inf)", "2.0 * gap / closing, np.inf)"),
    Change("eq. 19 inertia linear inside optimise()", "afep_sumo/core/ipso.py",
           "            w, c1, c2 = w_tab[it - 1], c1_tab[it - 1], c2_tab[it - 1]\n",
           "            w, c1, c2 = w_tab[it - 1], c1_tab[it - 1], c2_tab[it - 1]\n"
           "            w = params.w_max - (params.w_max - params.w_min) * (it - 1) / max(\n"
           "                n_iter - 1, 1)\n"),
    Change("eq. 23 weights uniform inside optimise()", "afep_sumo/core/ipso.py",
           "L = adaptive_weights(G)", "L = np.full(G.shape[1], 1.0 / max(G.shape[1], 1))",
           count=0),
    Change("dense limit re-check disabled", "afep_sumo/core/planner.py",
           "if np.any(dense > 1e-9) or not np.all(np.isfinite(dense)):", "if False:"),
    Change("arc form: the chain rule's s_ddot term dropped", "afep_sumo/core/planner.py",
           "    ddd = d2 * w * w + d1 * (sdd / span)\n", "    ddd = d2 * w * w\n"),
    Change("arc form: the start rate's a0 term dropped", "afep_sumo/core/planner.py",
           "b[:, 2] = (ddd0 - dd0 * a0 / v) * (S / v) ** 2", "b[:, 2] = ddd0 * (S / v) ** 2"),
    Change("arc form: a change that barely travels not refused", "afep_sumo/core/planner.py",
           "            M[_ROW_STEER, short] = np.maximum(M[_ROW_STEER, short], 1e3)\n",
           "            pass\n"),
    Change("lane keeping: the path's added bend unbounded", "afep_sumo/control/afep.py",
           "        bend = min(max(bend, -bend_max), bend_max)\n", ""),
    Change("a sample at rest read as a straight path", "afep_sumo/core/dynamics.py",
           "curvature = np.where(v < STANDSTILL_MPS, kr / om, yaw / v)", "curvature = yaw / v"),
    Change("no standoff behind a standing front vehicle", "afep_sumo/control/afep.py",
           "        return clear * left + need + STANDOFF_MARGIN_M",
           "        return 0.0"),
    Change("a slow vehicle merging from the other lane stood off", "afep_sumo/control/afep.py",
           "                or front.lane != self.lane):", "                ):"),
    Change("a turned body's reach read as half its width", "afep_sumo/core/scene.py",
           "        return self.half_extent if self.half_extent > half_w else half_w",
           "        return half_w"),
    Change("trigger takes the first (left) firing lane", "afep_sumo/core/trigger.py",
           "best = min(firing, key=lambda a: lane_preference_key(a.lane, a.u_a))",
           "best = firing[0]"),
    Change("trigger takes the last (right) firing lane", "afep_sumo/core/trigger.py",
           "best = min(firing, key=lambda a: lane_preference_key(a.lane, a.u_a))",
           "best = firing[-1]"),
    Change("trigger ranks firing lanes by U_a + U_c", "afep_sumo/core/trigger.py",
           "best = min(firing, key=lambda a: lane_preference_key(a.lane, a.u_a))",
           "best = min(firing, key=lambda a: lane_preference_key(a.lane, a.u_a + a.u_c))"),
    Change("trigger takes the highest U_a", "afep_sumo/core/trigger.py",
           "best = min(firing, key=lambda a: lane_preference_key(a.lane, a.u_a))",
           "best = max(firing, key=lambda a: lane_preference_key(a.lane, a.u_a))"),
    Change("own collision count switched off", "afep_sumo/report/metrics.py",
           "n_contacts = contact_onsets(overlap)", "n_contacts = 0"),
    Change("SUMO collisions not de-duplicated", "afep_sumo/report/metrics.py",
           "c.time - last_seen[pair] > 1.5 * dt", "c.time - last_seen[pair] > -1.0"),
    Change("SUMO collisions of the ego ignored", "afep_sumo/report/metrics.py",
           "if ego_id not in (c.collider, c.victim):", "if True:"),
)

#: what the workspace copies of the repository
COPY = ("afep_sumo", "tests", "scenarios", "sumo_nets", "pyproject.toml")


# --------------------------------------------------------------------------- generated mutants
_CMP_SWAP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt,
             ast.Eq: ast.NotEq, ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is}
_BIN_SWAP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult}


def _skipped_nodes(tree: ast.AST) -> set[int]:
    """ids of nodes inside docstrings, annotations and raise statements."""
    skip: set[int] = set()

    def mark(node: ast.AST | None) -> None:
        if node is not None:
            skip.update(id(n) for n in ast.walk(node))

    for node in ast.walk(tree):
        if isinstance(node, ast.Raise):
            mark(node)
        elif isinstance(node, ast.arg):
            mark(node.annotation)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            mark(node.returns)
        elif isinstance(node, ast.AnnAssign):
            mark(node.annotation)
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef)) and node.body and \
                isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant):
            mark(node.body[0])
    return skip


def generate(path: str) -> list[Change]:
    """Every single-site mutant of one module, as text changes of one source segment."""
    text = (ROOT / path).read_text()
    lines = text.splitlines(keepends=True)
    starts = [0]
    for ln in lines:
        starts.append(starts[-1] + len(ln))
    tree = ast.parse(text)
    skip = _skipped_nodes(tree)
    out: list[Change] = []

    def emit(node: ast.AST, new_node: ast.AST, what: str) -> None:
        a = starts[node.lineno - 1] + node.col_offset
        b = starts[node.end_lineno - 1] + node.end_col_offset
        old = text[a:b]
        new = ast.unparse(new_node)
        if isinstance(new_node, (ast.BinOp, ast.Compare, ast.BoolOp)) or new.startswith("-"):
            new = f"({new})"
        mutated = text[:a] + new + text[b:]
        out.append(Change(f"{path}:{node.lineno}: {what}: {old.strip()[:60]!r}", path,
                          old, mutated, whole=True))

    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Compare):
            for i, op in enumerate(node.ops):
                if type(op) in _CMP_SWAP:
                    ops = list(node.ops)
                    ops[i] = _CMP_SWAP[type(op)]()
                    emit(node, ast.Compare(node.left, ops, node.comparators),
                         f"{type(op).__name__} -> {type(ops[i]).__name__}")
        elif isinstance(node, ast.BinOp) and type(node.op) in _BIN_SWAP:
            new_op = _BIN_SWAP[type(node.op)]()
            emit(node, ast.BinOp(node.left, new_op, node.right),
                 f"{type(node.op).__name__} -> {type(new_op).__name__}")
        elif isinstance(node, ast.BoolOp):
            new_op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
            emit(node, ast.BoolOp(new_op, node.values), "and <-> or")
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            emit(node, node.operand, "unary minus removed")
        elif isinstance(node, ast.Constant) and not isinstance(node.value, str):
            v = node.value
            if isinstance(v, bool):
                emit(node, ast.Constant(not v), f"{v} -> {not v}")
            elif isinstance(v, int):
                emit(node, ast.Constant(v + 1), f"{v} -> {v + 1}")
            elif isinstance(v, float):
                emit(node, ast.Constant(2.0 * v if v else 1.0), f"{v} -> {2.0 * v if v else 1.0}")
    return out


# --------------------------------------------------------------------------- running
class Workspace:
    """A throw-away copy of the repository in which changes are applied and tested."""

    def __init__(self) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="afep-mutate-"))
        for name in COPY:
            src = ROOT / name
            if src.is_dir():
                shutil.copytree(src, self.dir / name,
                                ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            elif src.exists():
                shutil.copy2(src, self.dir / name)

    def run(self, change: Change, tests: tuple[str, ...], timeout_s: float) -> str:
        target = self.dir / change.path
        original = target.read_text()
        try:
            mutated = change.apply(original)
        except LookupError:
            return "not found"
        target.write_text(mutated)
        try:
            return self._pytest(tests, timeout_s)
        finally:
            target.write_text(original)

    def _pytest(self, tests: tuple[str, ...], timeout_s: float) -> str:
        pid = os.fork()
        if pid == 0:  # child: a fresh import of the package from the copy
            try:
                os.chdir(self.dir)
                sys.path.insert(0, str(self.dir))
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, 1)
                os.dup2(devnull, 2)
                import pytest

                code = pytest.main(["-x", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
                                    "-o", "addopts=", *tests])
            except BaseException:  # noqa: BLE001 - any failure of the child is a kill
                code = 99
            os._exit(int(code))
        deadline = time.monotonic() + timeout_s
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                code = os.waitstatus_to_exitcode(status)
                return "survived" if code == 0 else ("killed" if code in (1, 99) else
                                                     f"killed (exit {code})")
            if time.monotonic() > deadline:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return "killed (timeout)"
            time.sleep(0.05)

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def _site_key(name: str) -> str:
    """A mutant's name without its line number: ``module:line: what: 'source'`` -> what+source."""
    return name.split(": ", 1)[1] if ": " in name else name


def _wilson(k: int, n: int) -> tuple[float, float]:
    """The package's Wilson interval, loaded from its file under another name: importing
    ``afep_sumo`` here would hand the forked children the parent's unmutated modules."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_mutation_stats",
                                                  ROOT / "afep_sumo" / "report" / "stats.py")
    assert spec is not None and spec.loader is not None
    stats = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(stats)
    return stats.wilson_interval(k, n)


def _warm_imports() -> None:
    import hypothesis  # noqa: F401
    import numpy  # noqa: F401
    import pandas  # noqa: F401
    import pytest  # noqa: F401
    import scipy.optimize  # noqa: F401


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p1 = sub.add_parser("planted")
    p1.add_argument("names", nargs="*", help="substrings of planted-change names (default all)")
    p2 = sub.add_parser("mutants")
    p2.add_argument("modules", nargs="*", default=list(GUARDS))
    p2.add_argument("--max", type=int, default=0, help="at most this many mutants per module")
    p2.add_argument("--sample", type=int, default=0, metavar="N",
                    help="a uniform random sample of N mutants per module (seeded: --seed), "
                         "for an estimate of a module's score with its Wilson interval")
    p2.add_argument("--seed", type=int, default=0, help="the --sample's seed")
    p2.add_argument("--report", type=Path, help="write the survivors here (markdown)")
    p2.add_argument("--rerun", type=Path, metavar="REPORT",
                    help="run only the mutants that survived in this earlier --report (matched "
                         "by operator and source text, as lines move); the others count as "
                         "killed, so use it only when the tests have grown on the same code")
    p2.add_argument("--guards", nargs="+", metavar="TEST",
                    help="run these tests instead of the module's GUARDS (a subset can only "
                         "under-count the kills: its survivors are the ones to --rerun)")
    ap.add_argument("--timeout", type=float, default=300.0, help="per test session [s]")
    args = ap.parse_args(argv)

    _warm_imports()
    ws = Workspace()
    try:
        if args.cmd == "planted":
            chosen = [c for c in PLANTED if not args.names or any(n in c.name for n in args.names)]
            modules = sorted({c.path for c in chosen})
        else:
            modules = list(args.modules)
        guards = {m: tuple(args.guards) if getattr(args, "guards", None) else GUARDS[m]
                  for m in modules}
        for module in modules:  # the unchanged code must pass, or every "kill" means nothing
            result = ws.run(Change("baseline", module, "", "", count=0), guards[module],
                            args.timeout)
            if result != "survived":
                print(f"baseline: the guards of {module} fail on unchanged code ({result})")
                return 2
        if args.cmd == "planted":
            survived = 0
            for c in chosen:
                t0 = time.monotonic()
                result = ws.run(c, GUARDS[c.path], args.timeout)
                survived += result == "survived"
                print(f"{result:18s} {time.monotonic() - t0:6.1f} s  {c.name}", flush=True)
            return 1 if survived else 0
        survivors: list[tuple[str, str]] = []
        total = killed = 0
        earlier = None
        if args.rerun is not None:
            earlier = {_site_key(ln[2:].strip()) for ln in args.rerun.read_text().splitlines()
                       if ln.startswith("- ")}
        for module in args.modules:
            mutants = generate(module)
            if args.max:
                mutants = mutants[: args.max]
            if args.sample and args.sample < len(mutants):
                pick = np.random.default_rng([args.seed, len(mutants)]).choice(
                    len(mutants), size=args.sample, replace=False)
                mutants = [mutants[i] for i in sorted(pick)]
            m_killed = 0
            for c in mutants:
                if earlier is not None and _site_key(c.name) not in earlier:
                    total += 1  # killed in the earlier run by a subset of today's tests
                    killed += 1
                    m_killed += 1
                    continue
                result = ws.run(c, guards[module], args.timeout)
                total += 1
                if result == "survived":
                    survivors.append((module, c.name))
                    print(f"SURVIVED {c.name}", flush=True)
                else:
                    killed += 1
                    m_killed += 1
            lo, hi = _wilson(m_killed, len(mutants))
            print(f"{module}: {m_killed}/{len(mutants)} killed (Wilson 95 % {100 * lo:.1f} - "
                  f"{100 * hi:.1f} %)", flush=True)
        score = killed / total if total else 1.0
        print(f"mutation score: {killed}/{total} killed ({100 * score:.1f} %)")
        if args.report:
            lines = [f"mutation score: {killed}/{total} killed ({100 * score:.1f} %)", ""]
            lines += [f"- {name}" for _, name in survivors]
            args.report.write_text("\n".join(lines) + "\n")
        return 0
    finally:
        ws.close()


if __name__ == "__main__":
    sys.exit(main())
