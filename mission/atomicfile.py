"""Files replaced whole or not at all: the one atomic writer every package uses (missions, policies, models,
reports, parameter files, plots).

Each file goes to a temporary file beside it (unique name, so two writers never share one), is flushed and fsynced,
gets the permissions a plain ``open(path, "w")`` would leave, and is renamed over the target. A crash, a full disk or
a signal during the write leaves the previous file and no temporary beside it.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import BinaryIO

#: Writes a file's content to the binary file object it is given.
Writer = Callable[[BinaryIO], None]


def plain_write_mode(target: Path) -> int:
    """The permissions a plain ``open(target, "w")`` would leave: those of the file being replaced, else 0666 less
    the umask. (``mkstemp`` makes its file 0600, which the rename would otherwise keep.)"""
    try:
        return target.stat().st_mode & 0o7777
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


def _stage(target: Path, write: Writer) -> Path:
    """Write ``target``'s content to a flushed, fsynced temporary beside it and return the temporary's path."""
    directory = target.parent if str(target.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
    try:
        os.fchmod(fd, plain_write_mode(target))
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(tmp)


def write_files_atomic(files: Mapping[str | os.PathLike[str], Writer]) -> None:
    """Write every file, then rename each into place: none is replaced unless all could be written.

    :param files: target path -> function writing its content
    :raises OSError: a directory or file is not writable (no target has been replaced then)
    """
    staged: list[tuple[Path, Path]] = []
    try:
        for path, write in files.items():
            target = Path(path)
            staged.append((_stage(target, write), target))
        for tmp, target in staged:
            os.replace(tmp, target)
    finally:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)


def write_atomic(path: str | os.PathLike[str], write: Writer) -> None:
    """One file, whole or not at all. :raises OSError: not writable"""
    write_files_atomic({path: write})


def _text_writer(text: str) -> Writer:
    # surrogateescape: text carried over from a non-UTF-8 command line (a file name, say) is written back as its
    # original bytes instead of failing the whole write
    data = text.encode("utf-8", errors="surrogateescape")
    return lambda f: f.write(data)


def write_texts_atomic(texts: Mapping[str | os.PathLike[str], str]) -> None:
    """``write_files_atomic`` of UTF-8 texts. :raises OSError: not writable"""
    write_files_atomic({path: _text_writer(text) for path, text in texts.items()})


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """One UTF-8 text file, whole or not at all. :raises OSError: not writable"""
    write_atomic(path, _text_writer(text))


__all__ = ["Writer", "plain_write_mode", "write_atomic", "write_files_atomic", "write_text_atomic",
           "write_texts_atomic"]
