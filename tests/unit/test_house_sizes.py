"""The endpoint stays in rooms a newcomer can read: no source file over 500 lines, no class over 300 (issue 18)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ENDPOINT = Path(__file__).resolve().parents[2] / "sim_bridge" / "endpoint"
MAX_FILE_LINES = 500
MAX_CLASS_LINES = 300
SOURCES = sorted(ENDPOINT.rglob("*.py"))


def _class_spans(path: Path) -> list[tuple[str, int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [(node.name, node.end_lineno - node.lineno + 1) for node in ast.walk(tree)
            if isinstance(node, ast.ClassDef) and node.end_lineno is not None]


def test_the_endpoint_has_sources() -> None:
    assert len(SOURCES) > 10


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ENDPOINT)))
def test_file_and_class_sizes(path: Path) -> None:
    lines = len(path.read_text(encoding="utf-8").splitlines())
    assert lines <= MAX_FILE_LINES, f"{path.name}: {lines} lines (at most {MAX_FILE_LINES}): split it by role"
    for name, span in _class_spans(path):
        assert span <= MAX_CLASS_LINES, f"{path.name}: class {name} spans {span} lines (at most {MAX_CLASS_LINES})"


def test_a_class_span_is_measured_from_class_to_last_line(tmp_path: Path) -> None:
    src = tmp_path / "x.py"
    src.write_text("class A:\n    x = 1\n\n    def f(self):\n        return 2\n\n\nclass B:\n    pass\n")
    assert _class_spans(src) == [("A", 5), ("B", 2)]
