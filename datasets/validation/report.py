"""The views of a :class:`~.validate.ValidationReport`: terminal table, JSON, CSV."""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from workbench.core.io_utils import atomic_open, atomic_write_json
from workbench.core.io_utils import json_safe as _json_safe

from ..findings import CODES, Finding, Severity

SEVERITY_ORDER = {Severity.FATAL: 0, Severity.WARNING: 1, Severity.INFO: 2}


def json_safe(record: dict[str, Any]) -> dict[str, Any]:
    # NaN/inf are findings' values, and strict JSON cannot hold them: write them as text
    return _json_safe(record, nonfinite="text")


# --- output ------------------------------------------------------------------------------------


def findings_frame(findings: Iterable[Finding]):  # -> pandas.DataFrame (imported lazily)
    import pandas as pd

    columns = ["severity", "code", "file", "object_index", "field", "value", "message"]
    rows = [json_safe(f.to_dict()) for f in findings]
    df = pd.DataFrame(rows, columns=columns)
    df["object_index"] = df["object_index"].astype("Int64")
    return df


def write_json(report: Any, path: str | os.PathLike[str], *, make_parents: bool = True) -> None:
    """The full report as JSON at ``path`` (atomically); ``"-"`` writes it to standard output."""
    import json
    import sys

    if str(path) == "-":
        sys.stdout.write(json.dumps(report.to_dict(), indent=2, ensure_ascii=False, allow_nan=False) + "\n")
        return
    atomic_write_json(path, report.to_dict(), make_parents=make_parents)


def write_csv(report: Any, path: str | os.PathLike[str], *, make_parents: bool = True) -> None:
    """The findings as CSV at ``path`` (atomically); ``"-"`` writes them to standard output."""
    import sys

    if str(path) == "-":
        findings_frame(report.findings).to_csv(sys.stdout, index=False)
        return
    with atomic_open(path, "w", make_parents=make_parents) as fh:
        findings_frame(report.findings).to_csv(fh, index=False)


@dataclass
class _Table:
    headers: Sequence[str]
    rows: list[Sequence[str]] = field(default_factory=list)

    def render(self, max_width: int = 60) -> str:
        # the last column (the message) is never clipped: it is what the user reads; paths keep their end
        cells = [[_clip(str(c), max_width, tail=h == "file") for c, h in zip(row[:-1], self.headers)]
                 + [str(row[-1])] for row in [self.headers, *self.rows]]
        widths = [max(len(r[i]) for r in cells) for i in range(len(self.headers))]
        lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in cells]
        lines.insert(1, "  ".join("-" * w for w in widths))
        return "\n".join(lines)


def _clip(text: str, width: int, *, tail: bool = False) -> str:
    if len(text) <= width:
        return text
    return "..." + text[-(width - 3):] if tail else text[: width - 3] + "..."


def format_report(report: Any, *, max_rows: int = 40, per_code: int = 8,
                  more: str = "write them all with --json PATH or --csv PATH") -> str:
    """The terminal view: a summary line, counts per code, then the findings (fatal first).

    At most ``per_code`` findings of one code and ``max_rows`` in all are listed, so that one noisy
    code cannot hide the others; the rest are counted (all of them are in ``--json``/``--csv``;
    ``more`` says where, on the line that counts them).
    """
    fmt = "" if report.dataset is None else f" ({report.dataset.format})"
    lines = [f"{report.source}{fmt}: {report.num_images} images, {report.num_objects} objects, "
             f"{len(report.findings)} findings ({len(report.fatal)} fatal)"]
    if not report.findings:
        return lines[0] + "\nno problems found"
    counts = _Table(["code", "severity", "count", "description"])
    for code, n in report.counts().items():
        counts.rows.append([code, CODES[code][0].value, str(n), CODES[code][1]])
    lines += ["", counts.render(max_width=80), ""]
    shown, listed = _pick_rows(report, max_rows, per_code)
    table = _Table(["severity", "code", "file", "obj", "field", "value", "message"])
    for f in shown:
        table.rows.append([f.severity.value, f.code, _short_path(f.file), "" if f.object_index is None
                           else str(f.object_index), f.field or "", "" if f.value is None else str(f.value),
                           f.message or CODES[f.code][1]])
    lines.append(table.render())
    rest = len(report.findings) - listed
    if rest:
        lines.append(f"... and {rest} more findings ({more})")
    return "\n".join(lines)


def _pick_rows(report: Any, max_rows: int, per_code: int) -> tuple[list[Finding], int]:
    ordered = sorted(report.findings, key=lambda f: SEVERITY_ORDER[f.severity])
    taken: Counter[str] = Counter()
    shown = []
    for f in ordered:
        if len(shown) >= max_rows:
            break
        if taken[f.code] < per_code:
            taken[f.code] += 1
            shown.append(f)
    return shown, len(shown)


def _short_path(path: str | None) -> str:
    if not path:
        return ""
    try:
        rel = os.path.relpath(path)
    except ValueError:  # another drive on Windows
        return path
    return rel if len(rel) < len(path) else path
