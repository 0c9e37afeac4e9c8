"""The layers stay visible: sgcmg_jax <- identification <- sgcmg_design <- CLI / notebooks / benchmarks.

Read from the source files (ast), not from imported modules, so that a lazy import inside a
function counts as much as one at the top of a file.
"""

from __future__ import annotations

import ast
import json
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("sgcmg_jax", "identification", "sgcmg_design", "sgcmg_cli")
# which packages each may import (a package may always import itself)
ALLOWED = {
    "sgcmg_jax": set(),
    "identification": {"sgcmg_jax"},
    "sgcmg_design": {"sgcmg_jax", "identification"},
    "sgcmg_cli": {"sgcmg_jax", "identification", "sgcmg_design"},
}


def _modules():
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            rel = path.relative_to(REPO).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield ".".join(parts), path


def _imports(name: str, path: pathlib.Path) -> list[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved)."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.extend(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if node.module:  # `from . import models` imports the submodule only, not the package
                out.append(mod)
            out.extend(f"{mod}.{a.name}" for a in node.names)
    return out


MODULES = dict(_modules())
GRAPH = {m: {i for i in _imports(m, p) if i in MODULES} for m, p in MODULES.items()}


def test_no_import_runs_from_a_lower_layer_up():
    bad = []
    for m, p in MODULES.items():
        top = m.split(".")[0]
        for i in _imports(m, p):
            other = i.split(".")[0]
            if other in PACKAGES and other != top and other not in ALLOWED[top]:
                bad.append(f"{m} imports {i}")
    assert not bad, "\n".join(bad)


def test_no_import_circle():
    # a package's __init__ is a node like any other: a submodule importing it back is a circle
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in sorted(GRAPH[m]):
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n) :] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)
    assert not cycles, "import circles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_no_private_reach_in_from_outside_a_package():
    """Nothing outside sgcmg_jax (and tests) imports its private modules; nothing outside
    identification imports identification's; notebooks and benchmarks use public APIs only."""
    bad = []
    for m, p in MODULES.items():
        top = m.split(".")[0]
        for i in _imports(m, p):
            parts = i.split(".")
            if parts[0] in PACKAGES and parts[0] != top and any(x.startswith("_") for x in parts[1:]):
                bad.append(f"{m} imports {i}")
    for path in sorted((REPO / "benchmarks").glob("*.py")):
        for i in _imports("benchmarks." + path.stem, path):
            parts = i.split(".")
            if parts[0] in PACKAGES and any(x.startswith("_") for x in parts[1:]):
                bad.append(f"benchmarks/{path.name} imports {i}")
    for nb in sorted((REPO / "notebooks").glob("*.ipynb")):
        for cell in json.loads(nb.read_text(encoding="utf-8"))["cells"]:
            if cell["cell_type"] != "code":
                continue
            src = "".join(cell["source"])
            for line in src.splitlines():
                s = line.strip()
                if s.startswith(("import ", "from ")) and any(
                    f"{pkg}._" in s or (s.startswith(f"from {pkg} import _")) for pkg in PACKAGES
                ):
                    bad.append(f"notebooks/{nb.name}: {s}")
    assert not bad, "\n".join(bad)


def test_the_generic_fitter_names_no_model():
    """The fitter is model-agnostic: what is model-specific lives in identification/models."""
    generic = [
        p for m, p in MODULES.items() if m.startswith("identification.") and not m.startswith("identification.models")
    ]
    bad = []
    for path in generic + [REPO / "sgcmg_cli" / "fit.py"]:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Compare) and isinstance(node.left, ast.Attribute) and node.left.attr == "name":
                if any(isinstance(c, ast.Constant) and isinstance(c.value, str) for c in node.comparators):
                    bad.append(f"{path.relative_to(REPO)}:{node.lineno}: {ast.unparse(node)}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("pkg", ["sgcmg_jax", "identification", "sgcmg_design"])
def test_all_lists_only_what_exists_and_is_public(pkg):
    mod = __import__(pkg)
    assert hasattr(mod, "__all__"), f"{pkg} has no __all__"
    assert len(set(mod.__all__)) == len(mod.__all__), "a name is listed twice"
    missing = [n for n in mod.__all__ if not hasattr(mod, n)]
    assert not missing, f"{pkg}.__all__ lists names it does not define: {missing}"
    assert not [n for n in mod.__all__ if n.startswith("_")]


def test_typed_packages_ship_py_typed():
    for pkg in PACKAGES:
        assert (REPO / pkg / "py.typed").is_file(), f"{pkg}/py.typed is missing"


def _raises_not_implemented(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    for node in ast.walk(fn):
        if isinstance(node, ast.Raise) and node.exc is not None:
            exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
            if isinstance(exc, ast.Name) and exc.id == "NotImplementedError":
                return True
    return False


def _is_abstract(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    return any(ast.unparse(d).split(".")[-1] == "abstractmethod" for d in fn.decorator_list)


def test_no_not_implemented_stub_outside_an_abstract_method():
    """A plug-in implements its interface, it does not stub it: a narrow interface
    (``ParameterSpace``) is what a class that needs only names subclasses."""
    bad = []
    for p in MODULES.values():
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and _raises_not_implemented(node):
                if not _is_abstract(node):
                    bad.append(f"{p.relative_to(REPO)}:{node.lineno}: {node.name} raises NotImplementedError")
    assert not bad, "\n".join(bad)


# names under which the fitter holds a plug-in or a runner
_PLUGIN_OR_RUNNER = ("model", "runner", "space", "runner_type")


def test_no_hasattr_probing_of_a_plugin_or_runner():
    """The fitter calls what ``FitModel`` / ``ParameterSpace`` and ``AbstractRunner`` declare
    (with defaults there), never ``hasattr(model, ...)`` or ``getattr(runner, "...", default)``."""
    bad = []
    paths = [p for m, p in MODULES.items() if m.startswith(("identification", "sgcmg_design"))]
    for path in paths + [REPO / "sgcmg_cli" / "fit.py"]:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)):
                continue
            if node.func.id not in ("hasattr", "getattr") or not node.args:
                continue
            if node.func.id == "getattr" and len(node.args) < 3 and not isinstance(node.args[1], ast.Constant):
                continue  # getattr(obj, computed_name): a field read, not a probe
            target = node.args[0]
            names = {n.id for n in ast.walk(target) if isinstance(n, ast.Name)}
            names |= {n.attr for n in ast.walk(target) if isinstance(n, ast.Attribute)}
            if names & set(_PLUGIN_OR_RUNNER):
                bad.append(f"{path.relative_to(REPO)}:{node.lineno}: {ast.unparse(node)}")
    assert not bad, "\n".join(bad)


def test_the_runners_share_one_abstract_base():
    from identification.fitting._optimisers import RUNNERS, AbstractRunner

    assert all(issubclass(r, AbstractRunner) for r in RUNNERS.values())


# identification's rooms (issue 29): which room may import which.  The logs know no experiment,
# model or fit; experiments read logs; the plug-ins build on both; the fitter drives plug-ins.
# _schema (the JSON inputs' one schema layer), _errors and _options are shared by the rooms;
# _idim is an estimator on the logs.
ROOMS = ("logs", "experiments", "models", "fitting")
ROOM_ALLOWED = {
    "_schema": set(),
    "_errors": set(),
    "_options": {"_errors"},
    "logs": {"_schema"},
    "experiments": {"logs", "_schema"},
    "_idim": {"logs", "_errors"},
    "models": {"logs", "experiments", "_idim", "_errors", "_options", "_schema"},
    "fitting": {"logs", "experiments", "models", "_errors", "_options", "_schema"},
}


def _room(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "identification" or len(parts) < 2:
        return None
    return parts[1]


def test_identifications_rooms_import_only_downwards():
    bad = []
    for m, p in MODULES.items():
        room = _room(m)
        if room is None or room not in ROOM_ALLOWED:
            continue
        for i in _imports(m, p):
            other = _room(i)
            if other is None or other == room or i == "identification":
                continue
            if other not in ROOM_ALLOWED[room]:
                bad.append(f"{m} ({room}) imports {i} ({other})")
    assert not bad, "\n".join(bad)


def test_identification_has_few_top_level_modules_and_its_rooms():
    pkg = REPO / "identification"
    top = sorted(p.name for p in pkg.glob("*.py") if p.name != "__init__.py")
    assert len(top) <= 10, top
    for room in ROOMS:
        assert (pkg / room / "__init__.py").is_file(), f"identification/{room}/ is missing"
    assert not (pkg / "_logs.py").exists(), "the _logs shim is back"
    assert not (pkg / "models" / "_idim.py").exists(), "IDIM-LS is an estimator, not a plug-in"


def _functions(tree):
    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def test_library_modules_and_functions_stay_small():
    """No library module over 600 lines, no function over 120 (issue 29's measures)."""
    long_modules, long_functions = [], []
    for p in MODULES.values():
        text = p.read_text(encoding="utf-8")
        n = text.count("\n")
        if n > 600:
            long_modules.append(f"{p.relative_to(REPO)}: {n} lines")
        for fn in _functions(ast.parse(text)):
            length = (fn.end_lineno or fn.lineno) - fn.lineno + 1
            if length > 120:
                long_functions.append(f"{p.relative_to(REPO)}:{fn.lineno} {fn.name}: {length} lines")
    assert not long_modules and not long_functions, "\n".join(long_modules + long_functions)
