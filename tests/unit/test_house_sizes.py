"""The house stays readable: no source file of the daemon over 500 lines, no class over 300 (issue 18).

supervisor/learning/ (research code, split on its own) and supervisor/link.py (being split) are not counted yet.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
MAX_FILE_LINES = 500
MAX_CLASS_LINES = 300
NOT_YET = ("supervisor/learning/", "supervisor/link.py")


def _sources() -> list[Path]:
    paths = sorted((REPO / "supervisor").rglob("*.py"))
    return [p for p in paths if not p.relative_to(REPO).as_posix().startswith(NOT_YET)]


def long_files(paths: list[Path], root: Path = REPO, limit: int = MAX_FILE_LINES) -> list[str]:
    """Each file over ``limit`` lines, as 'path: n lines' (path from ``root``)."""
    out = []
    for p in paths:
        n = len(p.read_text(encoding="utf-8").splitlines())
        if n > limit:
            out.append(f"{p.relative_to(root)}: {n} lines")
    return out


def long_classes(paths: list[Path], root: Path = REPO, limit: int = MAX_CLASS_LINES) -> list[str]:
    """Each class (nested ones too) spanning over ``limit`` lines, decorators included, as 'path:Class: n'."""
    out = []
    for p in paths:
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"), str(p))):
            if isinstance(node, ast.ClassDef):
                first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
                n = (node.end_lineno or node.lineno) - first + 1
                if n > limit:
                    out.append(f"{p.relative_to(root)}:{node.name}: {n} lines")
    return out


def test_no_daemon_source_file_is_over_500_lines():
    assert _sources(), "no supervisor sources found"
    assert long_files(_sources()) == []


def test_no_daemon_class_is_over_300_lines():
    assert long_classes(_sources()) == []


def test_the_measures_see_a_long_file_and_a_long_class(tmp_path):
    """The checks themselves: a 501-line file and a 301-line class are found (so an empty answer means something)."""
    body = "\n".join(f"    x{i} = {i}" for i in range(300))
    src = tmp_path / "big.py"
    src.write_text("class Big:\n" + body + "\n" + "\n" * 199 + "y = 1\n", encoding="utf-8")
    assert long_files([src], root=tmp_path) == ["big.py: 501 lines"]
    assert long_classes([src], root=tmp_path) == ["big.py:Big: 301 lines"]
    src.write_text("class Small:\n" + body[: body.rindex("\n")] + "\n", encoding="utf-8")
    assert long_files([src], root=tmp_path) == long_classes([src], root=tmp_path) == []
