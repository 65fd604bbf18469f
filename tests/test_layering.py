"""The packages import one way: vcs_fmu <- fmu_build <- drake_plant, and no module closes a circle.

The import graph is read from the source (every ``import`` statement, lazy ones inside functions
included), so a test run sees what a reader sees. ``vcs_cli`` (the ``vcs`` entry point) is the one
composition root, the only module that imports every package; the sensor package, its Drake
systems included, imports nothing else of ours and names no other package's source folder.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("vcs_fmu", "fmu_build", "drake_plant", "vcs_cli")
COMPOSITION_ROOTS = {"vcs_cli", "vcs_cli.__main__"}
# What each package may import of ours, besides itself.
ALLOWED = {
    "vcs_fmu": set(),
    "fmu_build": {"vcs_fmu"},
    "drake_plant": {"vcs_fmu", "fmu_build"},
    "vcs_cli": {"vcs_fmu", "fmu_build", "drake_plant"},
}
# Inside the testbed the physics knows nothing of the runner or the evaluation built on it.
PLANT = "drake_plant.plant"
ABOVE_PLANT = ("drake_plant.testbed", "drake_plant.schedule", "drake_plant.simulate",
               "drake_plant.sensors", "drake_plant.evaluation", "drake_plant.cli")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def our_modules() -> dict[str, Path]:
    modules = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            modules[module_name(path)] = path
    return modules


def imported_names(path: Path, name: str) -> set[str]:
    """Every module name an import statement of this file names (lazy imports included)."""
    is_package = path.name == "__init__.py"
    package = name if is_package else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def import_graph() -> dict[str, set[str]]:
    modules = our_modules()
    graph = {}
    for name, path in modules.items():
        targets = set()
        for imported in imported_names(path, name):
            # "from a.b import c" names a.b.c when c is a module, else a.b.
            while imported and imported not in modules:
                imported = imported.rpartition(".")[0]
            if imported and imported != name:
                targets.add(imported)
        graph[name] = targets
    return graph


def package_of(module: str) -> str:
    return module.split(".")[0]


def test_packages_import_one_way():
    graph = import_graph()
    assert "vcs_fmu.sensor" in graph and "drake_plant.testbed" in graph  # the graph was read
    wrong = []
    for module, targets in graph.items():
        if module in COMPOSITION_ROOTS:
            continue
        own = package_of(module)
        for target in targets:
            other = package_of(target)
            if other != own and other not in ALLOWED[own]:
                wrong.append(f"{module} imports {target}")
    assert not wrong, "imports against the layering:\n" + "\n".join(sorted(wrong))


def test_only_the_composition_root_imports_every_package():
    graph = import_graph()
    reach = {m: {package_of(t) for t in targets} | {package_of(m)}
             for m, targets in graph.items()}
    everything = {m for m, packages in reach.items()
                  if {"vcs_fmu", "fmu_build", "drake_plant"} <= packages}
    assert everything == {"vcs_cli"}, sorted(everything)


def test_the_sensors_drake_face_lives_in_the_sensor_package():
    graph = import_graph()
    for name in ("vcs_fmu.drake.systems", "vcs_fmu.drake.fmu_sensor", "vcs_fmu.drake.diagram",
                 "vcs_fmu.drake.contact", "vcs_fmu.drake.fmu_system"):
        assert name in graph, f"{name} is missing"
    # the testbed builds its sensor with the users' helper, not by hand
    assert "vcs_fmu.drake.diagram" in graph["drake_plant.testbed"]
    for gone in ("drake_plant.diagram", "fmu_build.drake_system", "vcs_fmu.fmu_system"):
        assert gone not in graph, f"{gone} is back"


def test_the_sensor_package_names_no_other_packages_folder():
    """Paths into ``fmu_build/`` or ``drake_plant/`` written in the sensor package would make
    it reach up without an import statement."""
    wrong = []
    for path in sorted((ROOT / "vcs_fmu").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value in ("fmu_build", "drake_plant"):
                wrong.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value!r}")
    assert not wrong, "\n".join(wrong)


def test_plant_knows_nothing_above_it():
    graph = import_graph()
    plant = [m for m in graph if m == PLANT or m.startswith(PLANT + ".")]
    assert plant, "drake_plant.plant is missing"
    wrong = [f"{m} imports {t}" for m in plant for t in graph[m]
             if any(t == up or t.startswith(up + ".") for up in ABOVE_PLANT)]
    assert not wrong, "\n".join(sorted(wrong))


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of the graph as a list of modules, or None."""
    white, grey, black = 0, 1, 2
    colour = dict.fromkeys(graph, white)
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        colour[node] = grey
        stack.append(node)
        for target in sorted(graph.get(node, ())):
            if colour.get(target, black) == grey:
                return stack[stack.index(target):] + [target]
            if colour.get(target) == white:
                cycle = visit(target)
                if cycle:
                    return cycle
        stack.pop()
        colour[node] = black
        return None

    for node in sorted(graph):
        if colour[node] == white:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def test_no_import_circles():
    graph = {m: t for m, t in import_graph().items() if m not in COMPOSITION_ROOTS}
    # A package's __init__ re-exporting its modules is not a circle of ideas.
    for module in list(graph):
        graph[module] = {t for t in graph[module] if not module.startswith(t + ".")}
    cycle = find_cycle(graph)
    assert cycle is None, "import circle: " + " -> ".join(cycle)


@pytest.mark.parametrize("graph, circular", [
    ({"a": {"b"}, "b": {"c"}, "c": set()}, False),
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, True),
    ({"a": {"a2"}, "a2": set(), "b": {"b"}}, True),
])
def test_cycle_finder_finds_circles(graph, circular):
    assert (find_cycle(graph) is not None) == circular


def test_lazy_imports_count(tmp_path):
    source = tmp_path / "m.py"
    source.write_text("def f():\n"
                      "    from fmu_build.build import build_fmu\n"
                      "    import drake_plant\n")
    assert {"fmu_build.build", "fmu_build.build.build_fmu", "drake_plant"} <= imported_names(
        source, "vcs_fmu.m")
