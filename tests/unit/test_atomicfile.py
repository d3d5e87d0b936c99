"""The one atomic writer (mission.atomicfile): whole or nothing, fsynced, the mode a plain write leaves, all-or-none
for several files, non-UTF-8 text carried as its bytes; and every file-replacing writer of the project uses it."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from mission import atomicfile

REPO = Path(__file__).resolve().parents[2]


def test_a_replaced_file_keeps_its_mode_and_a_new_one_gets_the_umask_s(tmp_path: Path):
    old = tmp_path / "old.txt"
    old.write_text("before")
    old.chmod(0o640)
    atomicfile.write_text_atomic(old, "after")
    assert old.read_text() == "after" and stat.S_IMODE(old.stat().st_mode) == 0o640
    mask = os.umask(0o027)
    try:
        new = tmp_path / "new.txt"
        atomicfile.write_text_atomic(new, "x")
        assert stat.S_IMODE(new.stat().st_mode) == 0o640  # 0666 & ~027, not mkstemp's 0600
    finally:
        os.umask(mask)


def test_a_failing_writer_leaves_the_old_file_and_no_temporary(tmp_path: Path):
    path = tmp_path / "p.bin"
    path.write_bytes(b"old")

    def fail(f):
        f.write(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomicfile.write_atomic(path, fail)
    assert path.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["p.bin"]


def test_several_files_are_replaced_all_or_none(tmp_path: Path):
    a, b = tmp_path / "a.yaml", tmp_path / "sub" / "b.parm"  # b's directory does not exist: its write fails
    a.write_text("old a")
    with pytest.raises(OSError):
        atomicfile.write_texts_atomic({a: "new a", b: "new b"})
    assert a.read_text() == "old a" and sorted(p.name for p in tmp_path.iterdir()) == ["a.yaml"]
    (tmp_path / "sub").mkdir()
    atomicfile.write_texts_atomic({a: "new a", b: "new b"})
    assert (a.read_text(), b.read_text()) == ("new a", "new b")


def test_text_from_a_non_utf8_command_line_is_written_as_its_bytes(tmp_path: Path):
    name = os.fsdecode(b"caf\xe9.md")  # a Latin-1 file name, decoded by Python with surrogate escapes
    out = tmp_path / "report.md"
    atomicfile.write_text_atomic(out, f"-o {name}\n")
    assert out.read_bytes() == b"-o caf\xe9.md\n"
    atomicfile.write_text_atomic(tmp_path / name, "x")  # and such a name can be the target itself
    assert (tmp_path / name).read_text() == "x"


def test_no_other_module_replaces_files_by_hand():
    """One writer: no other module of the product stages a temporary and renames it into place itself."""
    offenders = []
    for package in ("mission", "supervisor", "sim_bridge"):
        for path in (REPO / package).rglob("*.py"):
            if path.name == "atomicfile.py":
                continue
            text = path.read_text()
            for needle in ("os.replace(", ".replace(path)", ".tmp\"", "os.fsync("):
                if needle in text:
                    offenders.append(f"{path.relative_to(REPO)}: {needle}")
    assert not offenders, offenders
