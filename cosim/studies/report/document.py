"""The report document being written: markdown cells and tables, the summary rows, the figures.

:class:`Report` collects the sections (markdown text), the summary rows (item, ours, thesis,
note) and the PNG files saved beside ``report.md``; :func:`cell`, :func:`md_table` and
:func:`rel_diff` format what goes into them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["cell", "md_table", "rel_diff", "pyplot", "Report"]


def cell(value: Any, spec: str = ".4f") -> str:
    """A table cell: ``value`` formatted by ``spec``; "–" for None/non-finite, yes/no for bools."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float, np.floating)):
        return f"{value:{spec}}"
    return str(value)


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A markdown table of ``rows`` under ``header``."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def rel_diff(ours: float | None, thesis: float | None) -> str:
    """(ours − thesis) / |thesis| as "+12 %"; "–" if either is missing or thesis is 0."""
    if ours is None or thesis is None or thesis == 0:
        return "–"
    return f"{100.0 * (ours - thesis) / abs(thesis):+.0f} %"


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class Report:
    """Collects markdown sections, the summary rows and the figures."""

    def __init__(self, out: Path, quick: bool) -> None:
        self.out = out
        self.quick = quick
        self.sections: list[str] = []
        self.summary: list[tuple[str, str, str, str]] = []
        self.figures: list[Path] = []

    def add(self, text: str) -> None:
        """Append one markdown section."""
        self.sections.append(text.strip() + "\n")

    def row(self, item: str, ours: str, thesis: str, note: str = "") -> None:
        """Add a row to the summary table at the top of the report."""
        self.summary.append((item, ours, thesis, note))

    def save(self, fig: Any, name: str) -> str:
        """Save the matplotlib figure as ``out/name`` (PNG), close it; its markdown link."""
        path = self.out / name
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        pyplot().close(fig)
        self.figures.append(path)
        return f"![{name}]({name})"
