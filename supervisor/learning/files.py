"""Text outputs of the research commands (evaluate's report, tune's best.yaml and best.parm) written whole or not
at all: a crash, a full disk or a signal during the write leaves the previous file, never a truncated one."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path


def write_texts_atomic(texts: Mapping[str | os.PathLike[str], str]) -> None:
    """Write every file to a temporary beside it, flushed to disk, then rename each into place: none is replaced
    unless all could be written. UTF-8; a file name carried over from a non-UTF-8 command line (Python's
    surrogate escapes) is written back as its original bytes instead of failing the whole write."""
    staged: list[tuple[Path, Path]] = []
    try:
        for path, text in texts.items():
            path = Path(path)
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            staged.append((tmp, path))
            with open(tmp, "w", encoding="utf-8", errors="surrogateescape") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
        for tmp, path in staged:
            os.replace(tmp, path)
    finally:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """One file, whole or not at all (see write_texts_atomic)."""
    write_texts_atomic({path: text})
