"""The package is a house with floors: imports go down only, and no module imports itself back.

The floors, bottom up (``LAYERS``): the foundation (``afep_sumo/__init__``, ``errors``,
``atomic``), the numerical ``core/``, the simulator boundary ``sim/``, the control loop
``control/``, the ``scenario/`` files, the ``report/`` files and the applications ``app/``. A
module may import its own floor and the floors below; :func:`check_package` walks every import
with ``ast`` (inside functions too) and lists each upward import, each cycle among the
package's modules, and each import inside a function that is not the deferral of a heavy
optional extra with a comment saying so; :func:`long_functions` lists every function longer
than ``MAX_FUNCTION_LINES``. The tests at the end plant each fault in a small package of their
own and watch the checker find it.

The functions' lengths, longest first (the figure of issue 14's goal)::

    python -c "import sys; sys.path[:0] = ['tests']; from test_layers import *; \
        print(*long_functions(PACKAGE, 60), sep='\n')"
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "afep_sumo"

#: Floors, bottom up: a module's floor is the first of these its dotted name starts with.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("afep_sumo", "afep_sumo.errors", "afep_sumo.atomic"),
    ("afep_sumo.core",),
    ("afep_sumo.sim",),
    ("afep_sumo.control",),
    ("afep_sumo.scenario",),
    ("afep_sumo.report",),
    ("afep_sumo.app",),
)
#: What may be imported inside a function: heavy optional extras (and SUMO's bindings, which the
#: simulator opens when a run starts), each with a comment on its line or the line above.
DEFERRABLE = ("matplotlib", "deap", "dask", "distributed", "numba", "libsumo", "traci", "sumo")
#: No function of the package is longer than this: its lines from ``def`` to its last line
#: (decorators left out; a method or a nested function counts on its own, and in its parent).
MAX_FUNCTION_LINES = 80


@dataclass(frozen=True)
class Import:
    module: str  # the importing module
    target: str  # the imported module (a package module's dotted name, or a foreign top name)
    line: int
    in_function: bool
    commented: bool


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, root: Path, modules: set[str]) -> list[Import]:
    name = _module_name(path, root)
    is_package = path.name == "__init__.py"
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    found: list[Import] = []

    def commented(node: ast.stmt) -> bool:
        here = lines[node.lineno - 1]
        above = lines[node.lineno - 2].strip() if node.lineno >= 2 else ""
        return "#" in here or above.startswith("#")

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            targets: list[str] = []
            if isinstance(child, ast.Import):
                targets = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    package = name.split(".") if is_package else name.split(".")[:-1]
                    package = package[:len(package) - child.level + 1]
                    base = ".".join(package + ([child.module] if child.module else []))
                # "from afep_sumo.core import dynamics" imports the module afep_sumo.core.dynamics
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in child.names]
            for target in dict.fromkeys(targets):
                found.append(Import(name, target, child.lineno, in_function,
                                    commented(child)))  # type: ignore[arg-type]
            visit(child, inner)

    visit(ast.parse(text, filename=str(path)), False)
    return found


def layer_of(module: str) -> int:
    best, rank = -1, -1
    for k, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), k
    if rank < 0:
        raise AssertionError(f"{module} is on no floor of LAYERS")
    return rank


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (or a module importing itself)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, ()):
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


@dataclass(frozen=True)
class Report:
    upward: list[str]
    cycles: list[list[str]]
    in_function: list[str]


def check_package(root: Path, top: str = "afep_sumo") -> Report:
    files = sorted(root.rglob("*.py"))
    modules = {_module_name(f, root) for f in files}
    imports = [i for f in files for i in _imports(f, root, modules)]
    own = [i for i in imports if i.target == top or i.target.startswith(top + ".")]
    upward = [f"{i.module}:{i.line} imports {i.target} (floor {layer_of(i.target)} > "
              f"{layer_of(i.module)})" for i in own if layer_of(i.target) > layer_of(i.module)]
    graph: dict[str, set[str]] = {}
    for i in own:
        if i.target in modules and i.target != i.module.rsplit(".", 1)[0]:
            graph.setdefault(i.module, set()).add(i.target)
    in_function = [f"{i.module}:{i.line} imports {i.target} inside a function"
                   + ("" if i.commented else " (no comment)")
                   for i in imports if i.in_function and (
                       i in own or i.target.split(".")[0] not in DEFERRABLE or not i.commented)]
    return Report(upward=upward, cycles=_cycles(graph), in_function=in_function)


def long_functions(root: Path, limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """Every function under ``root`` longer than ``limit`` lines, as ``path:line name: N
    lines``, longest first."""
    found = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                if n > limit:
                    found.append((-n, str(path.relative_to(root.parent)), node.lineno,
                                  node.name))
    return [f"{p}:{line} {name}: {-m} lines" for m, p, line, name in sorted(found)]


def test_imports_go_down_only() -> None:
    assert check_package(PACKAGE).upward == []


def test_no_import_cycles() -> None:
    assert check_package(PACKAGE).cycles == []


def test_imports_in_functions_only_defer_heavy_extras_with_a_comment() -> None:
    assert check_package(PACKAGE).in_function == []


def test_no_module_imports_another_ones_private_names() -> None:
    # a name another module needs is public (the trigger used to import five private names)
    found = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("afep_sumo"):
                found += [f"{path.relative_to(PACKAGE.parent)}:{node.lineno} {a.name}"
                          for a in node.names if a.name.startswith("_")
                          and not a.name.startswith("__")]
    assert found == []


def test_no_function_is_longer_than_80_lines() -> None:
    # issue 14: a long function mixing jobs is split into named parts (the compiled IPSO
    # kernel's included: its parts are inlined by numba, see ipso_kernel._INLINE)
    assert long_functions(PACKAGE) == []


def test_every_module_is_on_a_floor() -> None:
    for path in PACKAGE.rglob("*.py"):
        layer_of(_module_name(path, PACKAGE))


def test_the_readme_layout_table_matches_the_folders() -> None:
    # a newcomer finds a concept from the folder names: every folder has its row in the
    # README's layout table, and the row names every module in it
    readme = (PACKAGE.parent / "README.md").read_text(encoding="utf-8")
    table = readme.split("## Layout", 1)[1].split("\n## ", 1)[0]
    rows = {line.split("|")[1].strip().strip("`"): line for line in table.splitlines()
            if line.startswith("| `afep_sumo/")}
    folders = {"afep_sumo/"} | {f"afep_sumo/{p.parent.relative_to(PACKAGE)}/"
                                for p in PACKAGE.glob("*/__init__.py")}
    assert set(rows) == folders
    for folder, row in rows.items():
        modules = sorted((PACKAGE.parent / folder).glob("*.py"))
        missing = [m.stem for m in modules if m.stem not in ("__init__", "__main__")
                   and f"`{m.stem}`" not in row]
        assert not missing, f"README layout row of {folder} does not name {missing}"


# --------------------------------------------------------------------------- planted faults
def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "afep_sumo"
    for name, text in {"__init__.py": "", "core/__init__.py": "", "sim/__init__.py": "",
                       "app/__init__.py": "", **files}.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return root


def test_checker_finds_an_upward_import(tmp_path: Path) -> None:
    root = _package(tmp_path, {"core/fields.py": "from afep_sumo.sim import sumo\n",
                               "sim/sumo.py": "import numpy\n"})
    report = check_package(root)
    assert report.upward == ["afep_sumo.core.fields:1 imports afep_sumo.sim.sumo (floor 2 > 1)"]
    assert report.cycles == []


def test_checker_finds_a_cycle_hidden_in_a_function(tmp_path: Path) -> None:
    root = _package(tmp_path, {
        "app/a.py": "from afep_sumo.app import b\n",
        "app/b.py": "def f():\n    # deferred\n    from afep_sumo.app.a import x\n",
    })
    report = check_package(root)
    assert report.cycles == [["afep_sumo.app.a", "afep_sumo.app.b"]]
    assert report.in_function == ["afep_sumo.app.b:3 imports afep_sumo.app.a inside a function"]


def test_checker_allows_a_commented_heavy_extra_only(tmp_path: Path) -> None:
    root = _package(tmp_path, {"app/plots.py": (
        "def f():\n    import matplotlib  # optional extra\n\n"
        "def g():\n    import matplotlib\n\n"
        "def h():\n    import json  # stdlib: belongs at the top\n")})
    assert check_package(root).in_function == [
        "afep_sumo.app.plots:5 imports matplotlib inside a function (no comment)",
        "afep_sumo.app.plots:8 imports json inside a function",
    ]


def test_checker_finds_a_long_function(tmp_path: Path) -> None:
    def body(n: int, indent: str) -> str:
        return "".join(f"{indent}x{i} = {i}\n" for i in range(n))

    root = _package(tmp_path, {"core/long.py": (
        "def short():\n" + body(79, "    ")  # lines 1-80: the limit itself
        + "\n\nclass C:\n    def method(self):\n" + body(80, "        ")  # 84-164
        + "\n\ndef outer():\n    def inner():\n" + body(80, "        "))})  # 167-248, 168-248
    assert long_functions(root) == ["afep_sumo/core/long.py:167 outer: 82 lines",
                                    "afep_sumo/core/long.py:84 method: 81 lines",
                                    "afep_sumo/core/long.py:168 inner: 81 lines"]
