"""Writing result tables (Markdown, CSV, JSON) and figures (PNG), atomically."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from gcomreg.errors import FileFormatError
from gcomreg.io.atomic import atomic_path, atomic_write_text
from gcomreg.report.tables import ResultTable

__all__ = ["save_figure", "write_table"]


def write_table(path: str | os.PathLike[str], table: ResultTable, *, fmt: str | None = None) -> Path:
    """Write ``table`` as Markdown (``.md``), CSV (``.csv``) or JSON (``.json``), chosen by suffix."""
    p = Path(path)
    kind = fmt or p.suffix.lower().lstrip(".")
    if kind in ("md", "markdown"):
        text = table.to_markdown()
    elif kind == "csv":
        text = table.to_csv()
    elif kind == "json":
        text = table.to_json()
    else:
        raise FileFormatError(f"{p}: tables are written as .md, .csv or .json")
    atomic_write_text(p, text)
    return p


def save_figure(path: str | os.PathLike[str], figure: Any, *, dpi: int = 100) -> Path:
    """Save a matplotlib ``Figure`` as PNG, atomically (size in pixels = figure inches × dpi)."""
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise FileFormatError(f"{p}: figures are written as .png")
    with atomic_path(p) as tmp:
        figure.savefig(tmp, dpi=dpi, format="png")
    return p
