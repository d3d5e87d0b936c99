"""The `mission` CLI as an operator uses it (review findings)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mission.cli import main

LANGLEY = str(Path(__file__).resolve().parents[2] / "mission" / "examples" / "langley.yaml")


def test_plot_titles_the_box_the_legs_were_planned_with(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """`mission plot --box 10` planned 10 m legs but titled the picture 'bounding box 20 m' (the file's)."""
    from matplotlib.figure import Figure

    titles: list[str] = []
    savefig = Figure.savefig

    def record(fig: Figure, *args: object, **kwargs: object) -> None:
        titles.append(fig._suptitle.get_text())
        savefig(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    assert main(["plot", LANGLEY, "--box", "10", "-o", str(tmp_path / "l.png")]) == 0
    assert "128 legs" in capsys.readouterr().out
    assert len(titles) == 1 and "bounding box 10 m, longest leg" in titles[0]
