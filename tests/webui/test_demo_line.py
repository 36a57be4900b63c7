"""The line that names a demonstration in the demos list."""

from __future__ import annotations

from datetime import UTC, datetime

from server.schemas import DemonstrationPublic
from webui.demos_view import demo_line


def demonstration(note: str, true_return: float | None) -> DemonstrationPublic:
    return DemonstrationPublic(
        id=7,
        env="e",
        polarity="positive",
        uploader="ann",
        note=note,
        length=30,
        sha256="0" * 64,
        created_at=datetime(2026, 1, 1, tzinfo=UTC),
        true_return=true_return,
    )


def test_a_noted_demo_shows_its_note_id_length_return_and_uploader() -> None:
    line = demo_line(demonstration("a long good walk", -139.0))
    assert line == "**a long good walk** · #7 · 30 steps · env return **-139.0** · by ann"


def test_an_untitled_demo_names_its_id_once_and_leaves_out_an_unknown_return() -> None:
    line = demo_line(demonstration("", None))
    assert line.count("#7") == 1
    assert line == "**Demonstration #7** · 30 steps · by ann"
