"""Printable tables of evaluation results: every result record's ``lines()`` goes through here."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from typing import Any


def format_table(rows: Sequence[Sequence[str]]) -> tuple[str, ...]:
    """Align rows of cells into text lines: first column left-aligned, the others right-aligned.

    Args:
        rows: the header, then the data rows; every row has the header's number of cells.

    Returns:
        The header, a rule of dashes under it, then one line per data row.
    """
    if not rows:
        return ()
    widths = [max(len(row[column]) for row in rows) for column in range(len(rows[0]))]

    def line(row: Sequence[str]) -> str:
        cells = [row[0].ljust(widths[0])] + [cell.rjust(width) for cell, width in zip(row[1:], widths[1:])]
        return "  ".join(cells).rstrip()

    header = line(rows[0])
    return (header, "-" * len(header), *(line(row) for row in rows[1:]))


def scored_rows(per_family: Mapping[str, Mapping[str, Any]], totals: Mapping[str, Any]
                ) -> Iterator[tuple[str, str, Any]]:
    """``(family, method, counts.scores())`` of per-family counts (family -> method -> counts
    with a ``scores()``), then of ``totals`` as family ``all``: the rows of a results table."""
    for label, counts in [*per_family.items(), ("all", totals)]:
        for method, count in counts.items():
            yield label, method, count.scores()
