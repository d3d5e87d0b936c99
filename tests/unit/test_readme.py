"""The README stays the operator's page: at most 15 KB, every command in its table answers `--help`, every
document and picture it links to exists; docs/configuration.md is the configuration schema; `make demo` installs
the light [sim] extra only."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
MAX_README_BYTES = 15_000


def _section(text: str, title: str) -> str:
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start:end if end >= 0 else len(text)]


def table_commands(readme: str) -> list[list[str]]:
    """The first cell of every row of the "Commands" table, as argv: `supervisor run` -> ["supervisor", "run"]."""
    rows = re.findall(r"^\| `([^`]+)` \|", _section(readme, "Commands"), flags=re.MULTILINE)
    return [row.split() for row in rows]


def test_readme_is_at_most_15_kb():
    size = len(README.read_bytes())
    assert size <= MAX_README_BYTES, f"README.md is {size} bytes: move detail to docs/ (limit {MAX_README_BYTES})"


def test_the_command_table_lists_the_console_scripts():
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    commands = table_commands(README.read_text())
    assert {argv[0] for argv in commands} == set(scripts)
    assert ["supervisor", "run"] in commands and ["supervisor", "fly"] in commands


def _help_cases() -> list[list[str]]:
    return table_commands(README.read_text())


@pytest.mark.parametrize("argv", _help_cases(), ids=" ".join)
def test_every_command_in_the_table_has_help(argv: list[str]) -> None:
    """Run as the console script runs: its entry point from pyproject.toml, `--help` after the table's words."""
    module, func = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"][argv[0]].split(":")
    code = f"import sys; sys.argv[0] = {argv[0]!r}; from {module} import {func}; sys.exit({func}())"
    res = subprocess.run([sys.executable, "-c", code, *argv[1:], "--help"], capture_output=True, text=True,
                         timeout=120, cwd=REPO)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith(f"usage: {' '.join(argv)}"), res.stdout[:200]


def test_every_local_link_and_picture_exists():
    text = README.read_text()
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [t for t in targets if "://" not in t]
    assert "docs/configuration.md" in local and any(t.endswith(".png") for t in local)
    missing = [t for t in local if not (REPO / t).exists()]
    assert not missing, missing


def test_docs_configuration_is_the_schema():
    """docs/configuration.md holds the table generated from supervisor/config.py's SCHEMA, unchanged."""
    from supervisor.config import REFERENCE_BEGIN, REFERENCE_END, SCHEMA, reference_markdown

    doc = (REPO / "docs" / "configuration.md").read_text()
    block = doc[doc.index(REFERENCE_BEGIN):doc.index(REFERENCE_END) + len(REFERENCE_END)] + "\n"
    assert block == reference_markdown(), "regenerate: python -m supervisor.config --write docs/configuration.md"
    for section, keys in SCHEMA.items():
        for key in keys:
            assert f"| `{section}.{key}` |" in block


def test_write_reference_replaces_only_the_generated_block(tmp_path: Path) -> None:
    from supervisor.config import REFERENCE_BEGIN, REFERENCE_END, reference_markdown, write_reference

    doc = tmp_path / "configuration.md"
    doc.write_text(f"# title\n\nprose\n\n{REFERENCE_BEGIN}\n| stale |\n{REFERENCE_END}\n\nmore prose\n")
    assert write_reference(doc) is True
    assert doc.read_text() == f"# title\n\nprose\n\n{reference_markdown()}\nmore prose\n"
    assert write_reference(doc) is False


def test_make_demo_installs_only_the_sim_extra():
    """`make demo` needs flying and the simulator only: the [sim] extra, never torch or the [train] extra."""
    makefile = (REPO / "Makefile").read_text()
    demo_prereq = re.search(r"^demo: (\S+)$", makefile, flags=re.MULTILINE).group(1)
    stamp_var = demo_prereq.strip("$()")
    recipe = makefile[makefile.index(f"$({stamp_var}):"):]
    recipe = recipe[:recipe.index("\n\n")]
    installs = [line for line in recipe.splitlines() if "pip install" in line]
    assert any("-e '.[sim]'" in line for line in installs), installs
    assert not any(word in line for line in installs for word in ("torch", "train", "dev")), installs
    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert not any(dep.split(">")[0].split("=")[0] in {"torch", "stable-baselines3", "gymnasium"}
                   for dep in extras["sim"])
