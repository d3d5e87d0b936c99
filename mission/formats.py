"""Reading and writing mission files in every supported format, with one set of input checks.

| format | extensions | read | write |
|---|---|---|---|
| our YAML | .yaml, .yml | yes | yes |
| QGroundControl plan (JSON) | .plan | yes | no |
| QGC WPL 110 (Mission Planner, QGC) | .waypoints, .txt | yes | yes |

Files must be UTF-8 (an UTF-8 BOM is accepted) and at most :data:`MAX_FILE_BYTES`; anything else is refused
with a message that says what the file looks like (UTF-16, Latin-1, binary). Writing is atomic: the text
goes to a temporary file in the target directory, is flushed to disk and then renamed over the target, so
a failure never leaves a half-written file.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from mission import atomicfile
from mission.gcs_formats import WPL_HEADER, dumps_waypoints, loads_plan, loads_waypoints
from mission.model import Mission, MissionError
from mission.yaml_format import dumps_yaml, loads_yaml

#: Largest mission file read (bytes). A 10 000-item mission is well under 2 MiB in any format.
MAX_FILE_BYTES = 8 * 1024 * 1024

FORMATS = ("yaml", "plan", "waypoints")
_BY_EXTENSION = {".yaml": "yaml", ".yml": "yaml", ".plan": "plan", ".waypoints": "waypoints", ".txt": "waypoints"}
WRITABLE = ("yaml", "waypoints")


def format_of(path: str | os.PathLike[str], text: str | None = None) -> str:
    """The format of a file, from its extension, else from an unambiguous header (WPL, QGC plan).

    :param path: the file name
    :param text: its text, to sniff when the extension says nothing
    :raises MissionError: the format cannot be told
    """
    ext = Path(path).suffix.lower()
    if ext in _BY_EXTENSION:
        return _BY_EXTENSION[ext]
    if text is not None:
        head = text.lstrip()
        if head.startswith("QGC WPL"):
            return "waypoints"
        if head.startswith("{") and '"fileType"' in head[:4096]:
            return "plan"
    raise MissionError(f"{path}: unknown mission file type '{ext or '(none)'}' (use .yaml, .plan or .waypoints)")


def decode_text(data: bytes, source: str) -> str:
    """Bytes of a mission file as text, refusing anything but UTF-8 with a specific message.

    :param data: the file's bytes
    :param source: file name for error messages
    """
    if len(data) > MAX_FILE_BYTES:
        raise MissionError(f"{source}: file is {len(data)} bytes; mission files over {MAX_FILE_BYTES} bytes are "
                           "refused")
    if data.startswith((b"\xff\xfe", b"\xfe\xff")) or _looks_utf16(data):
        raise MissionError(f"{source}: file is UTF-16 encoded; save it as UTF-8")
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if b"\x00" in data:
        raise MissionError(f"{source}: binary data (NUL bytes), not a mission text file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        sample = data[exc.start:exc.start + 1]
        looks = "Latin-1/Windows-1252 text" if _looks_latin1(data) else "binary data"
        raise MissionError(f"{source}:{line}: not UTF-8 (byte {sample!r} at offset {exc.start}); it looks like "
                           f"{looks}: save it as UTF-8") from None
    controls = [c for c in text[:65536] if ord(c) < 32 and c not in "\t\n\r"]
    if controls:
        raise MissionError(f"{source}: binary data (control character {controls[0]!r}), not a mission text file")
    return text


def _looks_utf16(data: bytes) -> bool:
    """UTF-16 without BOM: printable ASCII in every other byte and NUL in the others."""
    head = data[:64]
    if len(head) < 8:
        return False
    for text, zeros in ((head[0::2], head[1::2]), (head[1::2], head[0::2])):
        if all(b == 0 for b in zeros) and all(32 <= b < 127 or b in (9, 10, 13) for b in text):
            return True
    return False


def _looks_latin1(data: bytes) -> bool:
    high = [b for b in data if b >= 0x80]
    return bool(high) and all(b >= 0xA0 for b in high) and len(high) < len(data) / 10


def loads_mission(data: bytes | str, source: str = "<mission>", fmt: str | None = None) -> Mission:
    """Parse a mission from bytes or text.

    :param data: the file content
    :param source: file name for messages (and for the format, from its extension, when ``fmt`` is None)
    :param fmt: "yaml", "plan" or "waypoints"; None to decide from ``source`` and the content
    :raises MissionError: one line naming the file, the place and what was expected
    """
    text = decode_text(data, source) if isinstance(data, bytes) else data
    kind = fmt or format_of(source, text)
    if kind == "yaml":
        mission = loads_yaml(text, source)
    elif kind == "plan":
        mission = loads_plan(text, source)
    elif kind == "waypoints":
        mission = loads_waypoints(text, source)
    else:
        raise MissionError(f"{source}: unknown format {kind!r} (one of {', '.join(FORMATS)})")
    mission.validate()
    return mission


def load_mission(path: str | os.PathLike[str], fmt: str | None = None) -> Mission:
    """Read a mission file in any supported format.

    :param path: the file
    :param fmt: force a format instead of deciding from the extension
    :raises MissionError: unreadable or invalid, with a message naming file, line and field
    """
    source = str(path)
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise MissionError(f"{source}: file is {size} bytes; mission files over {MAX_FILE_BYTES} bytes are "
                               "refused")
        with open(path, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except MissionError:
        raise
    except IsADirectoryError:
        raise MissionError(f"{source}: is a directory, not a mission file") from None
    except OSError as exc:
        raise MissionError(f"{source}: cannot read: {exc.strerror or exc}") from None
    return loads_mission(data, source, fmt)


def dumps_mission(mission: Mission, fmt: str) -> str:
    """The mission as text in a writable format ("yaml" or "waypoints")."""
    if fmt == "yaml":
        return dumps_yaml(mission)
    if fmt == "waypoints":
        return dumps_waypoints(mission)
    if fmt == "plan":
        raise MissionError("writing QGroundControl .plan files is not supported; write .waypoints, which QGC opens")
    raise MissionError(f"unknown format {fmt!r} (one of {', '.join(WRITABLE)})")


def write_atomic(path: str | os.PathLike[str], write: Callable[[BinaryIO], None]) -> None:
    """:func:`mission.atomicfile.write_atomic`, failures as the mission commands' error.

    :raises MissionError: the directory or the file is not writable
    """
    try:
        atomicfile.write_atomic(path, write)
    except OSError as exc:
        raise MissionError(f"{Path(path)}: cannot write: {exc.strerror or exc}") from None


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """``write_atomic`` of ``text`` as UTF-8, lines ending in LF. :raises MissionError: not writable"""
    write_atomic(path, lambda f: f.write(text.encode("utf-8")))


def save_mission(mission: Mission, path: str | os.PathLike[str], fmt: str | None = None) -> None:
    """Write a mission atomically; the format comes from the extension unless given.

    :param mission: the mission
    :param path: the target file
    :param fmt: "yaml" or "waypoints"; None to decide from the extension
    :raises MissionError: unsupported target format or a mission the format cannot hold
    """
    kind = fmt or format_of(path)
    write_text_atomic(path, dumps_mission(mission, kind))


__all__ = ["FORMATS", "MAX_FILE_BYTES", "WPL_HEADER", "WRITABLE", "decode_text", "dumps_mission",
           "format_of", "load_mission", "loads_mission", "save_mission", "write_atomic", "write_text_atomic"]
