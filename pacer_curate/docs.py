"""``make docs``: rewrite the generated parts of docs/ (the options table of docs/cli.md)."""

from __future__ import annotations

from pathlib import Path

from pacer_curate.config import options_markdown

BEGIN, END = "<!-- options:begin (make docs) -->\n", "<!-- options:end -->"


def write_options_table(doc: Path) -> None:
    text = doc.read_text()
    start, stop = text.index(BEGIN) + len(BEGIN), text.index(END)
    doc.write_text(text[:start] + options_markdown() + text[stop:])


if __name__ == "__main__":
    write_options_table(Path(__file__).resolve().parents[1] / "docs" / "cli.md")
