"""The layering of the code (docs/architecture.md), read from the source with ast: every
import statement, including those inside functions (a lazy import is still a dependency);
imports under `if TYPE_CHECKING:` are for annotations only and left out.

- ilc/ is the theory: it imports nothing from sim/ or scenarios/, nor mujoco, rerun or
  matplotlib.
- sim/ never imports scenarios/ (the command line sits on top).
- inside sim/, each subpackage imports only those above it (ALLOWED, docs/architecture.md's
  table), and no folder holds more than MAX_MODULES modules.
- the plants, their parameters and the trial loop never import the scenario schema
  (sim/scenario/config.py) or the run (sim/run/build.py, sim/run/runner.py): a scenario is
  turned into plants and laws in one place, sim/run/build.py.
- figures draw data: sim/figures/ imports no computing module of sim/ at run time (the
  vehicle geometry, sim/robots/vehicle.py, it may: the inputs figure draws delta from omega).
- the subcommands scenarios/cmd_*.py do not import the dispatcher scenarios/cli.py.
- no import cycle among the project's modules.
- the robot registry (sim/robots) is the one place that knows the plant kinds: no source
  file elsewhere compares a plant kind as a string, and each entry's factory is a plant
  module's function (the registry names it as a string, so the scan above cannot see it).
"""

import ast
import importlib
from pathlib import Path

from sim.robots import ROBOTS

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("ilc", "sim", "scenarios")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = _modules()


def _type_checking_blocks(tree: ast.AST) -> set[int]:
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for sub in node.body:
                skip.update(id(n) for n in ast.walk(sub))
    return skip


def _imports(name: str) -> set[str]:
    """Every module imported by module `name` (absolute names, project modules resolved to
    the module, not the attribute)."""
    path = MODULES[name]
    tree = ast.parse(path.read_text())
    skip = _type_checking_blocks(tree)
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            found.add(mod)
            found.update(f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in MODULES)
    return found


IMPORTS = {name: _imports(name) for name in MODULES}


def _project(mod: str) -> str | None:
    while mod and mod not in MODULES:
        if "." not in mod:
            return None
        mod = mod.rpartition(".")[0]
    return mod


def _offenders(importer_prefix: str, banned: tuple[str, ...]) -> list[str]:
    bad = []
    for name, mods in IMPORTS.items():
        if name != importer_prefix and not name.startswith(importer_prefix + "."):
            continue
        for m in mods:
            if any(m == b or m.startswith(b + ".") for b in banned):
                bad.append(f"{name} imports {m}")
    return sorted(bad)


def test_the_scan_sees_the_imports():
    # The scan itself: known imports are found, lazy ones included, TYPE_CHECKING ones not.
    assert "ilc.update" in IMPORTS["ilc.laws"]
    assert "sim.run.design_cache" in IMPORTS["sim.run.build"]  # imported inside gains()
    assert "sim.scenario.config" not in IMPORTS["sim.run.build"]  # under TYPE_CHECKING only
    assert len(MODULES) > 40


def test_ilc_is_pure_theory():
    assert _offenders("ilc", ("sim", "scenarios", "mujoco", "rerun", "matplotlib")) == []


def test_sim_does_not_import_the_command_line():
    assert _offenders("sim", ("scenarios",)) == []


# subpackage of sim/ -> the parts of sim/ it may import (docs/architecture.md, "Layers")
ALLOWED = {
    "sim.robots": ("sim.robots",),
    "sim.scenario": ("sim.robots", "sim.scenario"),
    "sim.recording": ("sim.robots", "sim.recording", "sim.colors"),
    "sim.run": ("sim.robots", "sim.scenario", "sim.run", "sim.recording", "sim.figures"),
    # the lab's steering-speed check fits circles as validate-model does
    "sim.lab": ("sim.robots", "sim.scenario", "sim.run", "sim.validation", "sim.lab"),
    "sim.sweeps": ("sim.robots", "sim.scenario", "sim.run", "sim.lab", "sim.sweeps", "sim.figures"),
    "sim.validation": ("sim.robots", "sim.run", "sim.validation"),
}
MAX_MODULES = 12  # per folder of sim/: a reader takes in a folder at a glance


def test_each_subpackage_of_sim_imports_only_those_above_it():
    bad = []
    for pkg, allowed in ALLOWED.items():
        for name, mods in IMPORTS.items():
            if name != pkg and not name.startswith(pkg + "."):
                continue
            for m in mods:
                p = _project(m)
                if p is None or not p.startswith("sim.") and p != "sim":
                    continue
                if p != "sim" and not any(p == a or p.startswith(a + ".") for a in allowed):
                    bad.append(f"{name} imports {p}")
    assert bad == []
    # every module of sim/ lies in a subpackage of the table, or is one of the top's own
    top = {"sim", "sim.api", "sim.colors"}
    loose = [
        n
        for n in MODULES
        if n.startswith("sim")
        and n not in top
        and not n.startswith(("sim.figures", *(p for p in ALLOWED)))
    ]
    assert loose == []


def test_no_folder_of_sim_holds_more_than_a_dozen_modules():
    folders: dict[Path, int] = {}
    for path in (ROOT / "sim").rglob("*.py"):
        folders[path.parent] = folders.get(path.parent, 0) + (path.name != "__init__.py")
    crowded = {str(f.relative_to(ROOT)): n for f, n in folders.items() if n > MAX_MODULES}
    assert crowded == {}


def test_plants_and_trial_loop_do_not_import_the_scenario_or_the_run():
    lower = (
        "sim.robots", "sim.robots.params", "sim.robots.vehicle", "sim.robots.plant",
        "sim.robots.channels", "sim.robots.kinematic", "sim.robots.jetracer.plant",
        "sim.robots.jetracer.tyre", "sim.robots.measurement", "sim.run.experiment",
        "sim.validation.check", "sim.scenario.references", "sim.scenario.feasibility",
        "sim.run.metrics", "sim.run.schedule",
    )  # fmt: skip
    bad = []
    for mod in lower:
        bad += _offenders(mod, ("sim.scenario.config", "sim.run.build", "sim.run.runner"))
    assert bad == []


def test_figures_import_no_computing_module():
    allowed = ("sim.figures", "sim.colors", "sim.robots.channels", "sim.robots.vehicle")
    bad = [
        f"{name} imports {m}"
        for name, mods in IMPORTS.items()
        if name.startswith("sim.figures")
        for m in mods
        if m.startswith("sim.") and not m.startswith(allowed)
    ]
    assert bad == []


def test_subcommands_do_not_import_the_dispatcher():
    bad = [
        f"{name} imports {m}"
        for name, mods in IMPORTS.items()
        if name.startswith("scenarios.cmd_")
        for m in mods
        if m == "scenarios.cli"
    ]
    assert bad == []


def test_no_import_cycle():
    graph = {
        name: {p for m in mods if (p := _project(m)) is not None and p != name}
        for name, mods in IMPORTS.items()
    }
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [])
    assert cycles == []


def _kind_constant(node: ast.AST) -> bool:
    """A plant kind written as a string literal, alone or in a tuple / list / set."""
    if isinstance(node, ast.Constant):
        return node.value in ROBOTS
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return any(_kind_constant(e) for e in node.elts)
    return False


def _kind_comparisons(tree: ast.AST) -> list[int]:
    """Lines of the comparisons that test a plant kind by its name: a kind's string
    against anything (design.model's values "kinematic" | "lag" are not plant kinds and
    are left out), or a `.kind` of a plant, its parameters or its world against anything
    but the registry."""
    lines = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Compare):
            continue
        sides = [node.left, *node.comparators]
        texts = [ast.unparse(n) for n in sides]
        if any(t.endswith("model") for t in texts):
            continue
        plant_kind = any(
            isinstance(n, ast.Attribute)
            and n.attr == "kind"
            and ast.unparse(n.value).split(".")[-1] in ("plant", "params", "world")
            for n in sides
        )
        if any(_kind_constant(n) for n in sides) or (plant_kind and "ROBOTS" not in texts):
            lines.append(node.lineno)
    return lines


def test_the_kind_scan_sees_a_comparison():
    # the scan itself on the forms the registry replaced (sim/validation/check.py,
    # sim/run/runner.py before)
    src = (
        'if world.kind not in ("kinematic", "mujoco"): pass\n'
        'if s.plant.kind == "mujoco": pass\n'
        "x = 1 if params.kind != other else 2\n"
        'if dc.model == "kinematic": pass\n'  # design.model, not a plant kind
        "if world.kind not in ROBOTS: pass\n"  # a registry lookup
    )
    assert _kind_comparisons(ast.parse(src)) == [1, 2, 3]


def test_the_plant_kind_is_compared_nowhere_outside_the_registry():
    bad = [
        f"{path.relative_to(ROOT)}:{line}"
        for name, path in MODULES.items()
        if not (name == "sim.robots" or name.startswith("sim.robots."))
        for line in _kind_comparisons(ast.parse(path.read_text()))
    ]
    assert bad == []


def test_registry_factories_are_plant_modules_below_the_run():
    for robot in ROBOTS.values():
        module, _, function = robot.factory.partition(":")
        assert module in MODULES, robot.factory
        assert callable(getattr(importlib.import_module(module), function)), robot.factory
        assert (
            _offenders(
                module, ("sim.scenario.config", "sim.run.build", "sim.run.runner", "scenarios")
            )
            == []
        )
