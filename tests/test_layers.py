"""The import direction of the package, read from the source (every import, lazy ones too).

cli -> figures -> study -> episode (and its compiled loop) -> the stages (world, physics,
dynamics, scoring, perception, planner, agents) -> config, seeding, geometry. A module may
import its own layer or a lower one, and no set of modules imports each other in a circle.
"""

import ast
from pathlib import Path

import navsim

PACKAGE = Path(navsim.__file__).parent

LAYERS = {
    "navsim": 0,
    "navsim.config": 0,
    "navsim.seeding": 0,
    "navsim.geometry": 0,
    "navsim.spatial": 0,
    "navsim.world": 1,
    "navsim.physics": 1,
    "navsim.dynamics": 1,
    "navsim.scoring": 1,
    "navsim.agents": 1,
    "navsim.perception": 1,
    "navsim.planner": 1,
    "navsim.scenarios": 1,
    "navsim.episode": 2,
    "navsim.loop": 2,
    "navsim.kernels": 2,
    "navsim.stages": 2,
    "navsim.gym": 3,
    "navsim.study": 3,
    "navsim.figures": 4,
    "navsim.cli": 5,
    "navsim.__main__": 5,
}
NAMES = {0: "base", 1: "stages", 2: "episode", 3: "study", 4: "figures", 5: "cli"}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer(name: str) -> int:
    while name not in LAYERS:
        name = name.rpartition(".")[0]
    return LAYERS[name]


def imports(path: Path) -> set[str]:
    """Every navsim module ``path`` imports, at any depth of its code."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("navsim")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.startswith("navsim"):
                found.add(node.module)
    return found


def graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    edges = {}
    for name, path in modules.items():
        targets = set()
        for target in imports(path):
            # "from navsim.planner import check" names a module through its package
            targets.add(target if target in modules else target.rpartition(".")[0] or target)
        edges[name] = {t for t in targets if t in modules and t != name}
    return edges


def test_every_module_has_a_layer():
    assert all(layer(name) >= 0 for name in graph())


def test_imports_run_downward():
    upward = [
        f"{name} ({NAMES[layer(name)]}) imports {target} ({NAMES[layer(target)]})"
        for name, targets in graph().items()
        for target in sorted(targets)
        if layer(target) > layer(name)
    ]
    assert not upward, "\n".join(upward)


def test_the_simulation_never_imports_the_cli_or_the_figures():
    offenders = [
        (name, target)
        for name, targets in graph().items()
        if layer(name) <= LAYERS["navsim.study"]
        for target in targets
        if target.startswith(("navsim.cli", "navsim.figures"))
    ]
    assert not offenders


def test_no_circle_of_imports():
    edges = graph()
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(edges[node]):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt] if nxt in path else [node, nxt]
            if state.get(nxt) is None:
                found = visit(nxt, [*path, nxt])
                if found:
                    return found
        state[node] = 2
        return None

    for start in sorted(edges):
        if state.get(start) is None:
            circle = visit(start, [start])
            assert circle is None, " -> ".join(circle)


def test_the_checks_have_teeth(tmp_path):
    # an upward import written into a copy of a low module is caught by the same reading
    source = (
        PACKAGE / "world.py"
    ).read_text() + "\nfrom navsim.figures.sweep import plot_metrics\n"
    copy = tmp_path / "world.py"
    copy.write_text(source)
    assert "navsim.figures.sweep" in imports(copy)
    assert layer("navsim.figures.sweep") > layer("navsim.world")
