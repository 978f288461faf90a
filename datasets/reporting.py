"""How the readers report: :class:`Reporter` (a problem raised when reading strictly, recorded when
lenient) and the progress bar the commands turn on."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

from .findings import CODES, Findings, Severity, report_or_raise


class Reporter:
    """Strict or lenient problem handling shared by the readers.

    Fatal codes raise :class:`InputError` when reading strictly (``findings is None``) and are recorded
    otherwise. Non-fatal codes (a size read from the header, a polygon turned into its box) never
    raise; they are recorded when collecting and always counted in ``notes``, so that ``lwb convert``
    can say what it converted.
    """

    def __init__(self, findings: Findings | None) -> None:
        self.findings = findings
        self.notes: Counter[str] = Counter()

    def problem(
        self,
        code: str,
        message: str,
        *,
        file: Path | str | None,
        field: str | None = None,
        value: Any = None,
        object_index: int | None = None,
    ) -> None:
        file_s = None if file is None else str(file)
        self.notes[code] += 1
        if CODES[code][0] is Severity.FATAL:
            report_or_raise(
                self.findings, code, message, file=file_s, field=field, value=value, object_index=object_index
            )
        elif self.findings is not None:
            self.findings.add(
                code, file=file_s, object_index=object_index, field=field, value=value, message=message
            )


def progress_bar(items: Any, *, desc: str, enabled: bool, unit: str = "file") -> Any:
    """``items``, with a tqdm bar when ``enabled`` and stderr is a terminal (never in logs, as in
    ``lwb validate``). The CLIs turn it on; the library's default is off."""
    if not enabled:
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc, unit=unit, leave=False, dynamic_ncols=True, disable=None)
