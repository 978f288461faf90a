"""``lwb validate SRC``: report every problem in a dataset; ``--fix OUT`` writes a cleaned copy.

Handlers import the heavy modules (Pillow, pandas) lazily so that ``lwb --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from workbench.core.errors import InputError

from ..validation.settings import ValidateSettings
from .args import parse_classes  # one --classes rule for every command

FORMATS = ("voc", "yolo", "coco")
#: The options' defaults: ValidateSettings' own (its module imports neither numpy nor Pillow).
DEFAULTS = ValidateSettings()


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "validate",
        help="check a dataset and report every problem (optionally write a fixed copy)",
        description="Read every annotation and image header of SRC (any supported layout) and report "
        "every finding with its code, file, object index, field, value and severity. The exit code is 1 "
        "when a fatal finding exists (see --fail-on), else 0.",
    )
    p.add_argument("src", metavar="SRC", help="dataset folder: VOC devkit, annotations/+images/, YOLO, COCO")
    p.add_argument("--format", choices=(*FORMATS, "cvat"), help="annotation format (default: detected)")
    p.add_argument("--layout", help="folder layout (default: detected)")
    p.add_argument("--classes", help="class list: comma-separated names or a file with one name per line")
    p.add_argument("--unique-classes", nargs="*", metavar="NAME",
                   help="each of these classes (all when none is named) is a site landmark that appears at "
                        "most once per image (names: comma- or space-separated; put SRC before the flag)")
    p.add_argument("--decode", action="store_true",
                   help="decode every image in full (slow; finds truncated files the header check misses)")
    p.add_argument("--iou", type=float, default=DEFAULTS.duplicate_iou,
                   help="IoU at which two same-class boxes are duplicates")
    p.add_argument("--min-size", type=float, default=DEFAULTS.min_box_size,
                   help="boxes under this many px are tiny")
    p.add_argument("--workers", type=int, default=DEFAULTS.workers, help="decoding threads (0: one per CPU)")
    p.add_argument("--json", metavar="PATH",
                   help="write the full report as JSON ('-': to standard output, the table then goes to "
                        "standard error)")
    p.add_argument("--csv", metavar="PATH", help="write the findings as CSV ('-': to standard output)")
    p.add_argument("--max-rows", type=int, default=40, help="findings listed on the terminal")
    p.add_argument("--fail-on", choices=("fatal", "warning", "never"), default="fatal",
                   help="which findings make the exit code 1 (default: fatal)")
    p.add_argument("-q", "--quiet", action="store_true", help="print the summary line only")
    g = p.add_argument_group("fixing")
    g.add_argument("--fix", type=Path, metavar="OUT",
                   help="write a cleaned copy to OUT (boxes clipped, degenerate ones dropped) "
                        "and OUT/fix_report.json")
    g.add_argument("--to", choices=FORMATS, help="format of the fixed copy (default: the source's)")
    g.add_argument("--to-layout", metavar="LAYOUT",
                   help="folder layout of the fixed copy (default: the source's when the format is kept)")
    g.add_argument("--image-mode", choices=("copy", "hardlink", "symlink"), default="copy",
                   help="how the fixed copy gets its images")
    g.add_argument("--keep-duplicates", action="store_true", help="do not drop duplicate boxes when fixing")
    g.add_argument("--overwrite", action="store_true",
                   help="the --fix folder may hold an earlier output of lwb validate --fix: replace it (only "
                        "files listed in its manifest; a folder holding others is refused); existing "
                        "--json and --csv files are replaced too")
    p.add_argument("--no-follow-symlinks", action="store_true",
                   help="refuse images that are symbolic links leading outside SRC (by default a link to a "
                        "real image is followed and counted)")
    p.set_defaults(func=_run, file_outputs=("json", "csv"), stdout_outputs=("json", "csv"))


def _unique(value: list[str] | None) -> bool | list[str]:
    if value is None:
        return False
    return True if not value else [n for v in value for n in v.split(",") if n]


def _exit_code(report, fail_on: str) -> int:
    from ..findings import Severity

    if fail_on == "never":
        return 0
    if fail_on == "warning":  # of the source, fixed or not
        return int(any(f.severity is not Severity.INFO for f in report.findings))
    # with --fix, what counts is what is left in the copy
    return report.exit_code if report.fix is None else report.fix.exit_code


def _check_report_paths(args: argparse.Namespace) -> None:
    """--json/--csv: '-' is standard output (once); a file's folder must exist (never created)."""
    from workbench.core.io_utils import require_parent_folder

    if args.json == "-" and args.csv == "-":
        raise InputError("--json and --csv cannot both go to standard output; give one of them a file",
                         field="--csv", value="-")
    for flag, value in (("--json", args.json), ("--csv", args.csv)):
        if value and value != "-":
            require_parent_folder(value, field=flag)


def _run(args: argparse.Namespace) -> int:
    import sys

    from ..validation.report import format_report, write_csv, write_json
    from ..validation.validate import ValidateSettings, validate

    _check_report_paths(args)  # before the (long) validation, not after it
    # With --json - or --csv -, standard output is the report's alone: the table goes to stderr
    terminal = sys.stderr if "-" in (args.json, args.csv) else sys.stdout
    if_exists = "replace" if args.overwrite else "fail"
    if args.fix is not None:  # refuse before the (long) validation, not after it
        from ..io import check_out_folder

        check_out_folder(args.fix, if_exists, "validate --fix")
    settings = ValidateSettings(
        unique_classes=_unique(args.unique_classes), decode_images=args.decode, duplicate_iou=args.iou,
        min_box_size=args.min_size, workers=args.workers, follow_symlinks=not args.no_follow_symlinks,
    )
    report = validate(args.src, settings, format=args.format, layout=args.layout,
                      classes=parse_classes(args.classes), progress=not args.quiet)
    if args.fix is not None:
        from ..validation.fix import format_fix, write_fixed

        report = write_fixed(report, args.fix, to=args.to, layout=args.to_layout, image_mode=args.image_mode,
                             drop_duplicates=not args.keep_duplicates, if_exists=if_exists,
                             progress=not args.quiet)
    text = format_report(report, max_rows=args.max_rows)
    print(text.splitlines()[0] if args.quiet else text, file=terminal)
    if report.fix is not None:
        print(format_fix(report.fix, max_rows=0 if args.quiet else 20), file=terminal)
    for value, write, what in ((args.json, write_json, "report"), (args.csv, write_csv, "findings")):
        if value:
            write(report, value, make_parents=False)  # a folder named by the user is never created
            if value != "-":
                print(f"{what} written to {value}", file=terminal)
    return _exit_code(report, args.fail_on)
