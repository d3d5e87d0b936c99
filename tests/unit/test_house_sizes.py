"""The house's rooms stay small enough to read (issue 18): no product source file over 500 lines, no class over
300 (measured with ast), and every module says in its docstring what it is for."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
MAX_FILE_LINES = 500
MAX_CLASS_LINES = 300
SOURCES = sorted(p for package in ("supervisor", "sim_bridge", "mission") for p in (REPO / package).rglob("*.py"))
#: files not yet split by role (issue 18 lists them); the list only shrinks
NOT_YET_SPLIT: frozenset[str] = frozenset()


def _class_spans(path: Path) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [(node.name, node.end_lineno - node.lineno + 1) for node in ast.walk(tree)
            if isinstance(node, ast.ClassDef) and node.end_lineno is not None]


def test_the_packages_have_sources() -> None:
    assert len(SOURCES) > 50


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(REPO)))
def test_file_and_class_sizes(path: Path) -> None:
    name = str(path.relative_to(REPO))
    text = path.read_text(encoding="utf-8")
    assert ast.get_docstring(ast.parse(text)) or not text.strip(), f"{name}: no module docstring"
    if name in NOT_YET_SPLIT:
        return
    lines = len(text.splitlines())
    assert lines <= MAX_FILE_LINES, f"{name}: {lines} lines (at most {MAX_FILE_LINES}): split it by role"
    for cls, span in _class_spans(path):
        assert span <= MAX_CLASS_LINES, f"{name}: class {cls} spans {span} lines (at most {MAX_CLASS_LINES})"


def test_the_not_yet_split_list_only_names_files_still_too_big() -> None:
    for name in NOT_YET_SPLIT:
        path = REPO / name
        if not path.exists():
            continue  # split into a package of the same name, or moved
        too_big = len(path.read_text(encoding="utf-8").splitlines()) > MAX_FILE_LINES or any(
            span > MAX_CLASS_LINES for _, span in _class_spans(path))
        assert too_big, f"{name} is house-sized now: take it off NOT_YET_SPLIT"


def test_a_class_span_is_measured_from_class_to_last_line(tmp_path: Path) -> None:
    src = tmp_path / "x.py"
    src.write_text("class A:\n    x = 1\n\n    def f(self):\n        return 2\n\n\nclass B:\n    pass\n")
    assert _class_spans(src) == [("A", 5), ("B", 2)]
