"""The project's import structure: the import-linter contract in pyproject.toml
(``[tool.importlinter]``: benchmarks.app above the rest of benchmarks above sim and
tracker, sim and tracker independent, tracker importing nothing of the project, no cycles
among the modules of a package), no import cycle at all in the module graph (grimp, package
``__init__`` modules included), and project imports at the top of modules."""
import ast
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("sim", "tracker", "benchmarks")
# Function-local imports of the project, each for a start-up cost measured where it is made:
# the command line imports each command's implementation in its body (its module
# docstring); a scenario's target check imports the target registry (trimesh); simulate
# imports the frame pipeline (renderer, targets). None means any module.
LOCAL_IMPORTS_ALLOWED = {"benchmarks/app/cli.py": None, "sim/scenario.py": {"targets"},
                         "sim/simulate.py": {"execution", "pipeline"}}


def lint_imports(cwd: Path, pythonpath: Path) -> subprocess.CompletedProcess:
    """Run the ``lint-imports`` console script in ``cwd`` (its pyproject.toml) on the
    packages found first on ``pythonpath``."""
    exe = Path(sys.executable).with_name("lint-imports")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(pythonpath), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([str(exe), "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


def import_cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """The strongly connected components of more than one module (each holds a cycle),
    Tarjan's algorithm, iterative."""
    adj = {m: sorted(graph.find_modules_directly_imported_by(m)) for m in sorted(graph.modules)}
    index, low, on, stack, out = {}, {}, set(), [], []
    for root in adj:
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = len(index)
                stack.append(v)
                on.add(v)
            if i < len(adj[v]):
                work.append((v, i + 1))
                w = adj[v][i]
                if w not in index:
                    work.append((w, 0))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[v])
    return out


def test_import_contract_is_kept():
    r = lint_imports(ROOT, ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 broken" in r.stdout


def test_no_import_cycle_in_the_project():
    g = grimp.build_graph(*PACKAGES, include_external_packages=False, exclude_type_checking_imports=True)
    assert {"sim.closed_loop", "benchmarks.app.cli", "tracker.base"} <= g.modules
    assert import_cycles(g) == []


def test_no_function_local_project_imports():
    found = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            allowed = LOCAL_IMPORTS_ALLOWED.get(rel, set())
            if allowed is None:
                continue
            for fn in ast.walk(ast.parse(path.read_text())):
                if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                for node in ast.walk(fn):
                    if isinstance(node, ast.ImportFrom):
                        ours = node.level > 0 or (node.module or "").split(".")[0] in PACKAGES
                        names = {node.module} if node.module else {a.name for a in node.names}
                    elif isinstance(node, ast.Import):
                        ours = any(a.name.split(".")[0] in PACKAGES for a in node.names)
                        names = {a.name for a in node.names}
                    else:
                        continue
                    if ours and not names <= allowed:
                        found.append(f"{rel}:{node.lineno}")
    assert found == []


# --- the checks fail where they should ------------------------------------------------------

def _write_tree(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        p = root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))


def test_a_broken_contract_fails_lint_imports(tmp_path):
    # the project's own contract shape on a toy tree where the low layer imports the high one
    _write_tree(tmp_path, {
        "pyproject.toml": """
            [tool.importlinter]
            root_packages = ["high", "low"]
            [[tool.importlinter.contracts]]
            name = "high above low"
            type = "layers"
            layers = ["high", "low"]
            """,
        "high/__init__.py": "", "high/a.py": "import low.b\n",
        "low/__init__.py": "", "low/b.py": "def f():\n    import high.a\n",
    })
    r = lint_imports(tmp_path, tmp_path)
    assert r.returncode != 0
    assert "high above low BROKEN" in r.stdout and "low.b -> high.a" in r.stdout


def test_import_cycles_finds_a_cycle_through_a_package_init(tmp_path):
    _write_tree(tmp_path, {
        "toy/__init__.py": "from .a import x\n",
        "toy/a.py": "from . import b\nx = 1\n",
        "toy/b.py": "import toy\n",
        "toy/c.py": "from . import a\n",
    })
    sys.path.insert(0, str(tmp_path))
    try:
        g = grimp.build_graph("toy", include_external_packages=False, cache_dir=None)
    finally:
        sys.path.remove(str(tmp_path))
    assert import_cycles(g) == [["toy", "toy.a", "toy.b"]]
