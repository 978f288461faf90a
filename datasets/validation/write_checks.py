"""The checks a command runs before it writes a dataset (``lwb convert``, ``lwb augment``).

They are ``lwb validate``'s: the source is read leniently and every image header and box is checked
(:func:`~.validate.validate` without ``decode_images``: a header read and the last
4 KB of each JPEG, so a cut file is found without decoding every image). A fatal finding stops the
command before anything is written, with the findings listed, unless the user asked for

* ``--fix``: the repairs of ``lwb validate --fix`` (:func:`~.fix.repair`), counted
  in the summary: boxes clipped or dropped, an annotation's size replaced by the image's own;
* ``--skip-invalid``: each object with a fatal finding is left out (its image keeps the others), so
  is each image whose file is missing, unreadable or of another size than its annotation says, and
  what the reader could not use at all; all counted in the summary.

Both together fix first and leave out what no fix resolves. Warnings (a box partly outside the
image, a grayscale photo) are written as they are, and counted.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

from workbench.core.annotations import Dataset
from workbench.core.errors import InputError

from ..findings import Finding, Severity
from .fix import Repair, change_line, repair
from .report import format_report
from .validate import ValidateSettings, ValidationReport, validate

MAX_LISTED = 20  # findings listed before a refusal (the rest are counted)


class FindingsError(InputError):
    """Fatal findings stop a writing command. ``str()`` is the one-line error (the first finding, how
    many there are, what to do); ``listing`` is the findings table printed above it; exit code 1,
    as ``lwb validate`` gives for the same findings."""

    exit_code = 1

    def __init__(self, line: str, listing: str, first: Finding) -> None:
        super().__init__(line, show_value=False)
        self.file, self.field, self.value = first.file, first.field, first.value
        self.listing = listing


@dataclass(frozen=True)
class Checked:
    """A source that passed the checks: ``dataset`` is what may be written."""

    report: ValidationReport
    repaired: Repair
    fix: bool
    skip_invalid: bool

    @property
    def dataset(self) -> Dataset:
        return self.repaired.dataset

    @property
    def linked_images(self) -> int:
        """Images that are symbolic links leading outside the source, followed (the checks refused
        any link to a non-image, and every such link under --no-follow-symlinks)."""
        return sum(f.code == "image_symlink" for f in self.report.findings)

    def summary_lines(self, *, max_changes: int = 10) -> list[str]:
        """What the checks changed and found, for the command's summary (indented lines)."""
        lines = []
        for flag, actions in (("--fix", ("resized", "clipped", "dropped", "image_excluded")),
                              ("--skip-invalid", ("skipped",))):
            picked = [c for c in self.repaired.changes if c.action in actions]
            if picked:
                counts = Counter(f"{c.action} {c.reason}" for c in picked)
                text = ", ".join(f"{key} {n}" for key, n in counts.most_common())
                lines.append(f"  {flag}: {len(picked)} change{'s' if len(picked) != 1 else ''} ({text})")
        changes = self.repaired.changes
        lines += [f"    {change_line(c)}" for c in changes[:max_changes]]
        if len(changes) > max_changes:
            lines.append(f"    ... and {len(changes) - max_changes} more (lwb validate "
                         f"{self.report.source} --fix OUT lists every change in fix_report.json)")
        warned = Counter(f.code for f in self.report.findings if f.severity is Severity.WARNING)
        if warned:
            text = ", ".join(f"{code} {n}" for code, n in warned.most_common())
            lines.append(f"  {sum(warned.values())} warnings in the source ({text}); lwb validate "
                         f"{self.report.source} lists them")
        return lines


def check_for_writing(
    src: str | os.PathLike[str],
    *,
    format: str | None = None,
    layout: str | None = None,
    classes: Sequence[str] | None = None,
    fix: bool = False,
    skip_invalid: bool = False,
    follow_symlinks: bool = True,
    progress: bool = False,
) -> Checked:
    """Read and check ``src`` as ``lwb validate`` does; apply ``fix``/``skip_invalid``.

    Raises :class:`FindingsError` when fatal findings remain, before anything is written.
    """
    report = validate(src, ValidateSettings(follow_symlinks=follow_symlinks), format=format, layout=layout,
                      classes=classes, progress=progress)
    repaired = repair(report, fix=fix, skip_invalid=skip_invalid)
    if repaired.unresolved:
        raise _refusal(report, repaired.unresolved, fix=fix)
    return Checked(report, repaired, fix, skip_invalid)


def refuse(exc: FindingsError, command: str) -> int:
    """Print the findings and the one error line on stderr; the exit code (1) for the handler."""
    print(exc.listing, file=sys.stderr)
    print(f"lwb {command}: error: {exc}", file=sys.stderr)
    return exc.exit_code


def _refusal(report: ValidationReport, unresolved: Sequence[Finding], *, fix: bool) -> FindingsError:
    view = dataclasses.replace(report, findings=tuple(unresolved), subjects=())
    listing = format_report(view, max_rows=MAX_LISTED, more=f"lwb validate {report.source} --json PATH "
                                                             "writes them all")
    fmt = "" if report.dataset is None else f" ({report.dataset.format})"
    head = (f"{report.source}{fmt}: {report.num_images} images, {report.num_objects} objects; "
            f"{len(unresolved)} fatal finding{'s' if len(unresolved) != 1 else ''}"
            f"{' that no fix can resolve' if fix else ''}")
    listing = "\n".join([head, *listing.splitlines()[1:]])
    first = unresolved[0]
    where = first.field
    if first.object_index is not None:
        obj = f"object[{first.object_index}]"
        where = f"{obj}.{first.field}" if first.field else obj
    message = first.message or first.code
    message = message if len(message) <= 200 else message[:200] + "..."
    base = str(InputError(message, file=first.file, field=where, value=first.value,
                          show_value=first.value is not None))
    base = base if base.endswith(".") else base + "."
    n = len(unresolved)
    count = (f"This is the first of {n} fatal findings (listed above), and nothing was written" if n > 1
             else "This fatal finding is listed above, and nothing was written")
    todo = ("no fix can resolve it: pass --skip-invalid as well to leave out what is invalid" if fix else
            "pass --fix to repair what can be repaired, or --skip-invalid to leave out what is invalid")
    return FindingsError(f"{base} {count}: {todo}.", listing, first)
