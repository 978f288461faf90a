"""``lwb convert SRC --to voc|yolo|coco OUT``: convert a dataset, copying or linking its images.

The handler imports the readers lazily so that ``lwb --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

FORMATS = ("voc", "yolo", "coco")
LAYOUTS = ("voc-devkit", "split-dirs", "side-by-side", "ultralytics", "coco")

# what each note in Dataset.info["notes"] means, for the summary
_NOTE_TEXT = {
    "polygon_converted": "polygon rows converted to their bounding box",
    "size_from_header": "image sizes read from the image header (no size in the annotation)",
    "image_unlabeled": "images without an annotation file",
    "label_orphan": "label files without an image (left out)",
    "split_overlap": "images listed in more than one split (first split kept)",
    "split_id_without_annotation": "split-list ids without an annotation file (ignored)",
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "convert",
        help="convert a dataset between VOC, YOLO and COCO",
        description="Read SRC (any supported layout: VOC devkit, annotations/ + images/, files beside their "
        "images, an Ultralytics tree or data.yaml, a COCO JSON) and write it to OUT in another format. "
        "Images are copied or linked; SRC is never modified. --merge combines several datasets into one.",
    )
    p.add_argument("src", metavar="SRC", help="dataset folder, YOLO data.yaml or COCO JSON file")
    p.add_argument("--to", required=True, choices=FORMATS, help="output format")
    p.add_argument("out", metavar="OUT", type=Path, help="output folder, new or empty (outside SRC)")
    p.add_argument("--format", choices=FORMATS, help="format of SRC (default: detected)")
    p.add_argument("--layout", choices=LAYOUTS, help="folder layout of SRC (default: detected)")
    p.add_argument(
        "--out-layout",
        choices=LAYOUTS,
        help="folder layout of OUT (default: voc-devkit, ultralytics or coco)",
    )
    p.add_argument("--classes", help="class order: comma-separated names or a file with one name per line")
    p.add_argument(
        "--merge",
        action="append",
        default=[],
        metavar="SRC2",
        help="another dataset to combine with SRC (repeatable; layout detected): classes are mapped by name, "
        "SRC's order first, and every remapped or added class is printed",
    )
    p.add_argument(
        "--link",
        choices=("copy", "hardlink", "symlink"),
        default="copy",
        help="how OUT gets its images (default: copy)",
    )
    add_write_check_args(p)
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="OUT may hold an earlier output of the workbench: replace it (only the files listed in its "
        ".lwb-manifest.json; a folder holding anything else is refused, naming a few); without it a "
        "non-empty OUT is refused",
    )
    p.add_argument(
        "--no-follow-symlinks",
        action="store_true",
        help="refuse images that are symbolic links leading outside SRC (by default a link to a real image "
        "is followed, and counted in the summary)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_run)


def add_write_check_args(p: argparse.ArgumentParser) -> None:
    """--fix and --skip-invalid: what a writing command does with the fatal findings of lwb validate."""
    g = p.add_argument_group(
        "invalid input", "SRC is checked as lwb validate checks it; a fatal finding stops the command "
        "before anything is written (exit code 1), unless one of these says what to do with it")
    g.add_argument("--fix", action="store_true",
                   help="repair what can be repaired, as lwb validate --fix does (boxes clipped to the "
                        "image, degenerate and duplicate boxes dropped, a size that disagrees with the image "
                        "file replaced by the file's), and count each change in the summary")
    g.add_argument("--skip-invalid", action="store_true",
                   help="leave out each object with a fatal finding (its image keeps the others) and each "
                        "image that cannot be written as annotated, counted in the summary; with --fix, what "
                        "no fix can resolve")


def parse_classes(value: str | None) -> list[str] | None:
    """``--classes``: a file with one name per line, or comma-separated names."""
    if value is None:
        return None
    path = Path(value)
    if path.is_file():
        return [line.strip() for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    return [name.strip() for name in value.split(",") if name.strip()]


def summary(ds, out: Path, target: str, sources=None, remapped=()) -> list[str]:
    """The lines ``lwb convert`` prints: what was read, what was written, what was converted.

    ``sources``: the datasets ``ds`` was merged from (default: ``ds`` itself), ``remapped``: what
    :func:`~workbench.datasets.io.merge_datasets` said about their classes.
    """
    from .findings import CODES, Severity

    sources = [ds] if sources is None else list(sources)
    rank = {"train": 0, "val": 1, "test": 2}
    named = sorted(ds.splits, key=lambda s: rank.get(s, len(rank)))  # stable: others keep their order
    splits = ", ".join(f"{s} {len(ds.subset(s))}" for s in named) or "none"
    lines = [
        f"read {src.info.get('layout', src.format)} ({src.format}) from {src.info.get('source', src.root)}"
        + (f": {len(src)} images, classes {', '.join(src.classes) or '-'}" if len(sources) > 1 else "")
        for src in sources
    ]
    lines += [f"  merged: {message}" for message in remapped]
    lines.append(
        f"wrote {target} to {out}: {len(ds)} images, {ds.num_objects} objects, {len(ds.classes)} classes "
        f"({', '.join(ds.classes) or '-'}); splits: {splits}"
    )
    notes: dict[str, int] = {}
    for src in sources:
        for code, n in (src.info.get("notes") or {}).items():
            notes[code] = notes.get(code, 0) + n
    # fatal codes are counted by the checks' own lines (write_checks.Checked.summary_lines)
    lines += [f"  {n} {_NOTE_TEXT.get(code, code)}" for code, n in sorted(notes.items())
              if n and CODES.get(code, (Severity.INFO,))[0] is not Severity.FATAL]
    if target == "yolo":
        flagged = sum(o.difficult or o.truncated or o.occluded for im in ds for o in im.objects)
        if flagged:
            lines.append(f"  {flagged} objects lose their difficult/truncated/occluded flags (YOLO has none)")
    return lines


def _run(args: argparse.Namespace) -> int:
    from .io import linked_images, merge_datasets, save_dataset

    if_exists = "replace" if args.overwrite else "fail"
    progress = not args.quiet
    classes = parse_classes(args.classes)
    from .write_checks import FindingsError, check_for_writing, refuse

    try:  # lwb validate's checks: a fatal finding stops here, before anything is written
        checked = [check_for_writing(src, format=fmt, layout=layout, classes=classes, fix=args.fix,
                                     skip_invalid=args.skip_invalid,
                                     follow_symlinks=not args.no_follow_symlinks, progress=progress)
                   for src, fmt, layout in [(args.src, args.format, args.layout),
                                            *((m, None, None) for m in args.merge)]]
    except FindingsError as exc:
        return refuse(exc, args.command)
    sources = [c.dataset for c in checked]
    for src in sources:
        if src.root.resolve() in args.out.resolve().parents:  # save_dataset allows it (lwb synth needs it)
            from workbench.errors import InputError

            raise InputError("output folder must lie outside the source dataset (inputs are never modified)",
                             file=args.out, field="out", value=str(src.root))
    ds, remapped = merge_datasets(*sources) if len(sources) > 1 else (sources[0], [])
    linked = linked_images(ds, follow_symlinks=not args.no_follow_symlinks)  # before anything is written
    out = save_dataset(ds, args.out, format=args.to, image_mode=args.link, layout=args.out_layout,
                       if_exists=if_exists, progress=progress)
    print("\n".join(summary(ds, out, args.to, sources, remapped)))
    for c in checked:
        print("\n".join(c.summary_lines()))
    if linked:
        print(f"  {linked} images are symbolic links leading outside the source folder (followed; "
              "--no-follow-symlinks refuses them)")
    return 0
