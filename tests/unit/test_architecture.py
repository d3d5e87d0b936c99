"""The house's plan holds (docs/architecture.md, issue 18): three floors with one direction of import, no import
circle between modules, and every module of the product named in the plan."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("mission", "sim_bridge", "supervisor")
#: what each floor must never import, anywhere in it (function-level imports included)
NEVER = {"mission": {"supervisor", "sim_bridge"}, "sim_bridge": {"supervisor"}}


def _modules() -> dict[str, Path]:
    mods = {}
    for package in PACKAGES:
        for path in (REPO / package).rglob("*.py"):
            name = ".".join(path.relative_to(REPO).with_suffix("").parts)
            mods[name.removesuffix(".__init__")] = path
    return mods


MODULES = _modules()


def _load_time_imports(path: Path) -> set[str]:
    """The product modules ``path`` imports when it is loaded: module-level imports (in try blocks too), not those
    under ``if TYPE_CHECKING`` nor inside functions; ``from pkg import sub`` counts as the submodule alone."""
    found: set[str] = set()

    def walk(nodes: list[ast.stmt]) -> None:
        for node in nodes:
            if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
                continue
            if isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                subs = [f"{node.module}.{alias.name}" for alias in node.names
                        if f"{node.module}.{alias.name}" in MODULES]
                found.update(subs)
                if len(subs) < len(node.names):
                    found.add(node.module)
            elif isinstance(node, ast.Try):
                walk(node.body)

    walk(ast.parse(path.read_text(encoding="utf-8")).body)
    return {name for name in found if name in MODULES}


def test_no_floor_imports_a_floor_above_it():
    wrong = []
    for name, path in MODULES.items():
        forbidden = NEVER.get(name.split(".")[0], set())
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets = ([alias.name for alias in node.names] if isinstance(node, ast.Import)
                       else [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0
                       else [])
            wrong += [f"{name} imports {t}" for t in targets if t.split(".")[0] in forbidden]
    assert not wrong, wrong


def test_no_import_circle_between_modules():
    graph = {name: _load_time_imports(path) - {name} for name, path in MODULES.items()}
    state: dict[str, int] = {}
    circles: list[list[str]] = []

    def visit(name: str, stack: list[str]) -> None:
        state[name] = 1
        stack.append(name)
        for dep in sorted(graph[name]):
            if state.get(dep) == 1:
                circles.append(stack[stack.index(dep):] + [dep])
            elif dep not in state:
                visit(dep, stack)
        stack.pop()
        state[name] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [])
    assert not circles, [" -> ".join(c) for c in circles]


def test_every_module_is_in_the_plan():
    plan = (REPO / "docs" / "architecture.md").read_text(encoding="utf-8")
    missing = [str(path.relative_to(REPO)) for name, path in sorted(MODULES.items())
               if path.name != "__main__.py" and f"`{path.relative_to(REPO).as_posix()}`" not in plan]
    assert not missing, f"docs/architecture.md does not name: {missing}"
