"""The import graph of the repository's packages, read statically with `ast`.

Every `import` statement counts, in-function ones included; only imports under
`if TYPE_CHECKING:` are skipped (they never run). The rules (CONTRIBUTING.md,
"Layout and the import rule"):

1. Layers: worlds < {sim, planners, optigeo} < experiments, and only these arrows
   between packages: sim -> worlds; planners -> optigeo's torch-free inference
   modules (`INFERENCE_MODULES`) and the import-free `worlds.pose`; optigeo -> nothing (the training core stands
   alone); experiments -> all four. Nothing imports experiments.
2. Third-party limits: planners is numpy-only navigation (no mujoco, no torch); sim
   never imports torch; the inference modules and what they import stay torch-free.
3. No import cycles between modules, nor between subpackages (a subpackage such as
   `sim.sensors` or `experiments.study` is one node).
4. Inside experiments, the command layer (`experiments.cli`, the modules of its
   COMMANDS table, `experiments.commands.args`) is imported by no library module.
5. In-function imports only where they buy something (`lazy_reason`): an optional or
   heavy package, a repo module whose import loads one, a command module (it parses
   its arguments, then imports what run() calls), or a module that every `optigeo`
   call loads to build its parser. `PENDING` lists those found with no such reason.
"""

from __future__ import annotations

import ast
import graphlib
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("worlds", "sim", "planners", "optigeo", "experiments")
ALLOWED = {"worlds": set(), "sim": {"worlds"}, "planners": {"optigeo", "worlds"}, "optigeo": set(),
           "experiments": {"worlds", "sim", "planners", "optigeo"}}
# What planners may use of optigeo: the torch-free inference modules (runtime imports geometry,
# both check K with intrinsics).
INFERENCE_MODULES = {"optigeo.runtime", "optigeo.alignment", "optigeo.geometry", "optigeo.atomic",
                     "optigeo.intrinsics"}
# ... and of worlds: the import-free pose type (worlds/__init__ loads its registry lazily)
PLANNER_MODULES = INFERENCE_MODULES | {"worlds.pose"}
FORBIDDEN = {"planners": {"mujoco", "torch"}, "sim": {"torch"}}
TORCH = {"torch", "torchvision", "timm"}
# Runtime dependencies that one feature alone needs and whose import costs (`python -X
# importtime -c "import X"`, 2-core CPU): onnxruntime 0.15-0.2 s (ONNX depth sources),
# matplotlib.pyplot 0.5-1.3 s (figures), OpenEXR 0.2-0.4 s (the ClearGrasp reader).
# mujoco, scipy and cv2 cost as much but most code needs them; tqdm (45 ms), PIL (13 ms)
# are cheap.
HEAVY_RUNTIME = {"onnxruntime", "matplotlib", "OpenEXR"}
OPTIONAL_TRANSITIVE = {"safetensors", "triton"}  # come with timm / torch
BACKEND_SPECIFIC = {"mujoco.egl"}  # importable only where EGL is the GL backend
COMMAND_LAYER = {"experiments.cli", "experiments.commands.args"}  # besides the COMMANDS modules
IMPORT_NAME = {"stable-baselines3": "stable_baselines3"}

# In-function imports with no reason of rule 5 still to be hoisted (module -> names): none
# left. The test fails when a new one appears, and when one listed here is fixed (then delete
# it here).
PENDING: dict[str, set[str]] = {}


@dataclass(frozen=True)
class Import:
    module: str  # the importing module, e.g. "sim.render"
    target: str  # what it imports, absolute: "worlds.optics", "numpy"
    line: int
    function: str | None  # the outermost enclosing function; None at module level


@lru_cache(maxsize=None)
def modules() -> dict[str, Path]:
    """Every module of the repo's packages: dotted name -> file."""
    found = {}
    for f in sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")):
        parts = list(f.relative_to(ROOT).with_suffix("").parts)
        found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return found


def repo_module(target: str) -> str | None:
    """The repo module an import target names (its longest matching prefix), or None."""
    while target and target not in modules():
        target = target.rpartition(".")[0]
    return target or None


def _targets(node: ast.Import | ast.ImportFrom, module: str, is_package: bool) -> list[str]:
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:  # relative: resolve against the importing module's package
        package = module.split(".") if is_package else module.split(".")[:-1]
        base = ".".join(package[:len(package) - node.level + 1] + ([base] if base else []))
    subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules()]
    return subs or [base]  # `from a import b`: the module a.b when there is one, else a


@lru_cache(maxsize=None)
def imports() -> tuple[Import, ...]:
    """Every import statement of every module, with its enclosing function."""
    found: list[Import] = []

    def walk(node: ast.AST, module: str, is_package: bool, function: str | None) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                found.extend(Import(module, t, child.lineno, function) for t in _targets(child, module, is_package))
            inner = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else None
            walk(child, module, is_package, function or inner)

    for module, path in modules().items():
        walk(ast.parse(path.read_text(), str(path)), module, path.name == "__init__.py", None)
    return tuple(found)


def _where(i: Import) -> str:
    path = modules()[i.module].relative_to(ROOT) if i.module in modules() else i.module
    return f"{path}:{i.line} imports {i.target}"


@lru_cache(maxsize=None)
def optional_packages() -> frozenset[str]:
    """Import names of the packages of pyproject.toml's extras (the test tools aside)."""
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    names = set(OPTIONAL_TRANSITIVE)
    for extra, requirements in extras.items():
        for req in requirements if extra != "test" else ():
            dist = req.split(";")[0].split("[")[0]
            for sep in "=<>!~ ":
                dist = dist.split(sep)[0]
            names.add(IMPORT_NAME.get(dist.lower(), dist.lower().replace("-", "_")))
    return frozenset(names)


@lru_cache(maxsize=None)
def heavy_modules() -> frozenset[str]:
    """Repo modules whose import loads an optional or heavy package: they import one, or
    such a repo module, at module level."""
    heavy_packages = optional_packages() | HEAVY_RUNTIME
    heavy = {i.module for i in imports() if i.function is None and i.target.split(".")[0] in heavy_packages}
    while more := {i.module for i in imports() if i.function is None and repo_module(i.target) in heavy} - heavy:
        heavy |= more
    return frozenset(heavy)


@lru_cache(maxsize=None)
def command_modules() -> frozenset[str]:
    """The modules of experiments/cli.py's COMMANDS table, read statically."""
    for node in ast.parse((ROOT / "experiments" / "cli.py").read_text()).body:
        target = getattr(node, "target", None) or (getattr(node, "targets", None) or [None])[0]
        if isinstance(target, ast.Name) and target.id == "COMMANDS":
            table = ast.literal_eval(node.value)
            return frozenset(m for v in table.values() for m in (v.values() if isinstance(v, dict) else [v]))
    raise AssertionError("experiments/cli.py has no COMMANDS table")


@lru_cache(maxsize=None)
def startup_modules() -> frozenset[str]:
    """The repo modules every `optigeo` call loads to build its parser. Measured in a
    fresh interpreter: add_arguments calls code that imports in turn."""
    code = ("import sys, experiments.cli as cli; cli.build_parser(); "
            f"print(' '.join(m for m in sys.modules if m.split('.')[0] in {PACKAGES!r}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    return frozenset(out.stdout.split())


def lazy_reason(i: Import) -> str | None:
    """Why an in-function import is justified (rule 5), or None."""
    if i.target.split(".")[0] in optional_packages():
        return "optional package"
    if i.target.split(".")[0] in HEAVY_RUNTIME or i.target in BACKEND_SPECIFIC:
        return "heavy or backend-specific package"
    if repo_module(i.target) in heavy_modules():
        return "its import loads an optional or heavy package"
    if i.module in COMMAND_LAYER | command_modules():
        return "command module"
    if i.module in startup_modules():
        return "loaded by every `optigeo` call to build the parser"
    return None


def layer_violations(found) -> list[str]:
    bad = []
    for i in found:
        src, dst = i.module.split(".")[0], repo_module(i.target)
        if dst is None or dst.split(".")[0] == src:
            continue
        if dst.split(".")[0] not in ALLOWED[src]:
            bad.append(f"{_where(i)}: {src} may import only {sorted(ALLOWED[src]) or 'nothing of the repo'}")
        elif src == "planners" and dst not in PLANNER_MODULES:
            bad.append(f"{_where(i)}: planners may use only {sorted(PLANNER_MODULES)} of optigeo and worlds")
    return bad


def third_party_violations(found) -> list[str]:
    bad = [f"{_where(i)}: not in {i.module.split('.')[0]}" for i in found
           if i.target.split(".")[0] in FORBIDDEN.get(i.module.split(".")[0], ())]
    todo, seen = list(INFERENCE_MODULES), set()  # what the inference modules import, transitively
    while todo:
        module = todo.pop()
        seen.add(module)
        for i in (i for i in found if i.module == module):
            if i.target.split(".")[0] in TORCH:
                bad.append(f"{_where(i)}: the inference path needs no torch")
            if repo_module(i.target) and repo_module(i.target) not in seen:
                todo.append(repo_module(i.target))
    return bad


def _node(module: str) -> str:
    """A subpackage (sim.sensors, experiments.study) is one node; other modules are their own."""
    head = ".".join(module.split(".")[:2])
    return head if module.count(".") and modules().get(head, Path()).name == "__init__.py" else module


def cycles(found, group=lambda m: m) -> list[list[str]]:
    """The import cycles among the groups of modules, each as [a, b, ..., a] where each
    imports the next; one edge of each is set aside to find the next. [] when none."""
    edges: dict[str, set[str]] = {}  # module -> what it imports: graphlib's predecessors
    for i in found:
        dst = repo_module(i.target)
        # a package's __init__ importing its own modules is not a cycle
        if dst and group(dst) != group(i.module) and not dst.startswith(i.module + "."):
            edges.setdefault(group(i.module), set()).add(group(dst))
    out = []
    while True:
        try:
            graphlib.TopologicalSorter(edges).prepare()
            return out
        except graphlib.CycleError as exc:
            loop = list(exc.args[1])  # each node is imported by the next
            edges[loop[1]].discard(loop[0])
            out.append(loop[::-1])


def command_layer_violations(found) -> list[str]:
    layer = COMMAND_LAYER | command_modules()
    return [_where(i) for i in found if repo_module(i.target) in layer and i.module not in layer]


def unexplained_lazy(found) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for i in found:
        if i.function and lazy_reason(i) is None:
            out.setdefault(i.module, set()).add(i.target)
    return out


def test_the_scan_sees_the_repository():
    assert {"worlds", "sim.render", "planners.navigator", "optigeo.runtime", "experiments.cli"} <= set(modules())
    assert any(i.module == "optigeo.runtime" and i.target == "onnxruntime" and i.function for i in imports())
    assert {"torch", "mitsuba", "ray"} <= optional_packages() and "numpy" not in optional_packages()
    assert "experiments.commands.study" in command_modules() and "experiments.cli" in startup_modules()
    assert "optigeo.models" in heavy_modules() and "worlds.optics" not in heavy_modules()


# One planted violation per rule: each checker must see it.
PLANTED = [
    ("layers", layer_violations, Import("planners.costmap", "sim.camera", 1, None)),
    ("layers", layer_violations, Import("planners.costmap", "optigeo.train", 1, "f")),
    ("layers", layer_violations, Import("worlds.registry", "experiments.cli", 1, None)),
    ("third party", third_party_violations, Import("planners.costmap", "mujoco", 1, "f")),
    ("third party", third_party_violations, Import("optigeo.alignment", "torch", 1, "f")),
    ("command layer", command_layer_violations,
     Import("experiments.study.runner", "experiments.commands.args", 1, None)),
    ("lazy", lambda f: list(unexplained_lazy(f)), Import("optigeo.metrics", "numpy", 1, "f")),
]


@pytest.mark.parametrize("rule,check,planted", PLANTED, ids=[f"{r}:{p.module}->{p.target}" for r, _, p in PLANTED])
def test_checkers_see_a_planted_violation(rule, check, planted):
    assert not check([]) and check([planted])


def test_cycle_finder_sees_a_planted_cycle():
    back_to_render = Import("sim.frame", "sim.render", 1, "f")  # sim.render imports sim.frame
    planted = [c for c in cycles(imports() + (back_to_render,)) if c not in cycles(imports())]
    assert any({"sim.frame", "sim.render"} <= set(c) for c in planted)
    back_to_study = Import("experiments.io", "experiments.study.runner", 1, "f")  # study imports io
    planted = [c for c in cycles(imports() + (back_to_study,), _node) if c not in cycles(imports(), _node)]
    assert any({"experiments.io", "experiments.study"} <= set(c) for c in planted)


def test_packages_import_only_the_layers_below():
    assert not layer_violations(imports()), "\n".join(layer_violations(imports()))


def test_third_party_limits():
    assert not third_party_violations(imports()), "\n".join(third_party_violations(imports()))


@pytest.mark.parametrize("level", ["module", "subpackage"])
def test_no_import_cycles(level):
    found = cycles(imports(), (lambda m: m) if level == "module" else _node)
    assert not found, "\n".join(" imports ".join(c) for c in found)


def test_library_modules_never_import_the_command_layer():
    assert not command_layer_violations(imports()), "\n".join(command_layer_violations(imports()))


def test_in_function_imports_have_a_reason():
    found = unexplained_lazy(imports())
    new = {m: sorted(t - PENDING.get(m, set())) for m, t in found.items() if t - PENDING.get(m, set())}
    fixed = {m: sorted(t - found.get(m, set())) for m, t in PENDING.items() if t - found.get(m, set())}
    assert not new, f"in-function imports with no reason (import them at module level): {new}"
    assert not fixed, f"no longer found, delete them from PENDING: {fixed}"

