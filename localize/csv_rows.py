"""Rows of the small CSV files localize reads (poses, ranges, distances): a leaf of the package."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

from workbench.core.config import suggest
from workbench.core.errors import InputError


def read_csv_rows(path: str | Path, required: Sequence[str]) -> list[dict[str, str]]:
    """A CSV's rows as stripped strings (a BOM read away); :class:`InputError` naming a missing file or
    a ``required`` column that is not there."""
    file = str(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            columns = [c.strip() for c in (reader.fieldnames or [])]
            rows = [{k.strip(): (v or "").strip() for k, v in row.items() if k is not None} for row in reader]
    except FileNotFoundError:
        raise InputError("file not found", file=file, show_value=False) from None
    for col in required:
        if col not in columns:
            raise InputError(
                f"missing required column {col!r}.{suggest(col, columns)} Columns found: "
                f"{', '.join(columns) or '(none)'}", file=file, field=col, show_value=False,
            )
    return rows
