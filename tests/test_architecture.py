"""The layering of the package, read from its source (ast) and checked at import time.

* no import cycle between the modules of ``ilc_opt`` (every import counts: module level,
  inside functions and under ``TYPE_CHECKING``);
* no module imports a ``_private`` name of another module (package-internal helper
  *modules* such as ``ilc_opt._validate`` are allowed);
* every module's layer is that of its longest matching package prefix in :data:`LAYERS`;
  it imports modules of its own layer or of earlier ones only;
* no module outside ``ilc_opt.domains.quadrotor`` imports it (the benchmark loads the
  quadrotor study from its problem file); importing every generic module leaves the
  quadrotor domain unimported; no generic module spells a quadrotor metric name;
* no module binds a module by name at call time (``importlib.import_module``) except
  those in :data:`LATE_BINDINGS`, each for the reason given there.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PKG = REPO / "ilc_opt"
QUAD = "ilc_opt.domains.quadrotor"
#: modules outside the domain allowed to import it, and why
DOMAIN_USERS: dict[str, str] = {}  # no generic module imports a domain
#: modules that import a module by name when called (invisible to the checks above), and why
LATE_BINDINGS: dict[str, str] = {
    "ilc_opt": "the package root imports the public names on first access (PEP 562)",
    "ilc_opt.learning.views": "the .plot() methods of the runner's and the result store's "
                              "objects draw with ilc_opt.plots, the layer above them",
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _in_a_package(path: Path) -> bool:
    """Whether every folder from the package root to ``path`` is a package (a ``.py`` file
    elsewhere is package data, e.g. the bench's problem file, not a module)."""
    return all((d / "__init__.py").is_file()
               for d in [path.parent, *path.parent.parents] if d.is_relative_to(PKG))


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py")) if _in_a_package(p)}


def _is_package(name: str) -> bool:
    return MODULES.get(name, Path()).name == "__init__.py"


def _imports(name: str) -> list[tuple[str, list[str], int]]:
    """(imported module, imported names, line) of every import statement of a module."""
    tree = ast.parse(MODULES[name].read_text())
    package = name if _is_package(name) else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.append((target, [a.name for a in node.names], node.lineno))
    return out


def _edges(name: str) -> set[str]:
    """The ilc_opt modules a module imports (a ``from pkg import sub`` names ``pkg.sub``)."""
    found = set()
    for target, names, _ in _imports(name):
        if target in MODULES:
            found.add(target)
        for n in names:
            if f"{target}.{n}" in MODULES:
                found.add(f"{target}.{n}")
    found.discard(name)
    return found


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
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

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_module_graph_has_no_cycle():
    graph = {m: _edges(m) for m in MODULES}
    assert sum(map(len, graph.values())) > 100  # the parser sees the imports
    assert _cycles(graph) == []


#: the layers of the package docstring, lowest first: a module imports modules of its own
#: layer or of earlier ones; a layer is a tuple of package prefixes (add a subpackage by
#: adding its prefix to a layer, or a new tuple where it belongs)
ORDER: tuple[tuple[str, ...], ...] = (
    ("ilc_opt.errors", "ilc_opt._version", "ilc_opt._validate", "ilc_opt._vec",
     "ilc_opt._codegen", "ilc_opt._json", "ilc_opt._names", "ilc_opt._html"),
    ("ilc_opt.core",),
    ("ilc_opt.qp",),
    ("ilc_opt.laws",),
    ("ilc_opt.estimation",),
    ("ilc_opt.learning",),
    ("ilc_opt.problems",),
    ("ilc_opt.io",),
    ("ilc_opt.plots",),
    ("ilc_opt.sweep",),
    ("ilc_opt.commands",),
    ("ilc_opt.domains",),
)
#: package prefix -> layer (1 = lowest)
LAYERS: dict[str, int] = {prefix: k for k, group in enumerate(ORDER, 1) for prefix in group}


def _layer(module: str) -> int:
    """The layer of a module: that of its longest matching package prefix."""
    if module == "ilc_opt":
        return len(ORDER) + 1  # the package root re-exports the public API of the layers
    found = [p for p in LAYERS if module == p or module.startswith(p + ".")]
    assert found, f"{module}: give it a layer in ORDER (and the package docstring)"
    return LAYERS[max(found, key=len)]


def test_every_module_has_a_layer():
    assert {_layer(m) for m in MODULES} == set(range(1, len(ORDER) + 2))


def test_the_longest_prefix_gives_the_layer():
    assert _layer("ilc_opt.core.model") == LAYERS["ilc_opt.core"]
    assert _layer("ilc_opt.io.logs.ulog") == LAYERS["ilc_opt.io"]
    assert _layer("ilc_opt.errors") == 1


def test_modules_import_only_their_layer_or_the_ones_above():
    bad = [f"{m} (layer {_layer(m)}) imports {t} (layer {_layer(t)})"
           for m in MODULES for t in _edges(m)
           if _layer(t) > _layer(m) and not (m in DOMAIN_USERS and t.startswith(QUAD))]
    assert bad == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_private_name_is_imported_across_modules():
    bad = [f"{m}:{line} imports {n} from {target}"
           for m in MODULES for target, names, line in _imports(m)
           for n in names if n.startswith("_") and not n.startswith("__")]
    assert bad == []


def test_only_the_domain_imports_the_quadrotor_domain():
    users = sorted(m for m in MODULES if not (m == QUAD or m.startswith(QUAD + "."))
                   and any(t == QUAD or t.startswith(QUAD + ".") for t in _edges(m)))
    assert users == sorted(DOMAIN_USERS), users


def test_generic_modules_do_not_spell_quadrotor_metric_names():
    from ilc_opt.domains.quadrotor import QuadrotorDomain, inspection_problem  # noqa: F401
    from ilc_opt.problems.problem import build_problem

    problem = build_problem(REPO / "problems" / "opl_inspection.py")
    names = {m.name for m in problem.domain.metrics}
    assert {"waypoint_error_max", "rotor_speed_min"} <= names
    for m, path in MODULES.items():
        if m.startswith(QUAD) or m in DOMAIN_USERS:
            continue
        strings = {n.value for n in ast.walk(ast.parse(path.read_text()))
                   if isinstance(n, ast.Constant) and isinstance(n.value, str)}
        assert not names & strings, (m, names & strings)


def test_importing_every_generic_module_leaves_the_domain_unimported():
    generic = [m for m in MODULES if not m.startswith(QUAD) and m not in DOMAIN_USERS]
    code = ("import importlib, sys\n"
            f"for m in {generic!r}:\n"
            "    importlib.import_module(m)\n"
            f"print(sorted(k for k in sys.modules if k.startswith({QUAD!r})))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


@pytest.mark.parametrize("name", ["ilc_opt", "ilc_opt.laws", "ilc_opt.sweep",
                                  "ilc_opt.domains.quadrotor", "ilc_opt.qp"])
def test_public_api_lists_resolve(name):
    import importlib

    mod = importlib.import_module(name)
    missing = [n for n in mod.__all__ if not hasattr(mod, n)]
    assert missing == []


def _binds_by_name(name: str) -> bool:
    """Whether a module calls ``import_module`` / ``__import__`` (binds a module by name)."""
    tree = ast.parse(MODULES[name].read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            called = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if called in ("import_module", "__import__"):
                return True
    return False


def test_only_the_listed_modules_bind_modules_by_name():
    assert sorted(m for m in MODULES if _binds_by_name(m)) == sorted(LATE_BINDINGS)


def test_the_late_binding_of_the_plots_stays_in_the_plots_package():
    from ilc_opt.learning import views

    assert views.PLOTS_PACKAGE == "ilc_opt.plots"
    assert _layer(views.PLOTS_PACKAGE) == LAYERS["ilc_opt.plots"]
