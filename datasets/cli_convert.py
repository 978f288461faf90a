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
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="OUT may hold an earlier dataset: replace it (its Annotations/, JPEGImages/, images/, labels/, "
        "annotations/, ImageSets/ and top-level image/xml/txt/json/yaml files); without it a non-empty OUT "
        "is refused",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_run)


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
    lines += [f"  {n} {_NOTE_TEXT.get(code, code)}" for code, n in sorted(notes.items()) if n]
    if target == "yolo":
        flagged = sum(o.difficult or o.truncated or o.occluded for im in ds for o in im.objects)
        if flagged:
            lines.append(f"  {flagged} objects lose their difficult/truncated/occluded flags (YOLO has none)")
    return lines


def _run(args: argparse.Namespace) -> int:
    from .io import load_dataset, merge_datasets, save_dataset

    if_exists = "replace" if args.overwrite else "fail"
    progress = not args.quiet
    classes = parse_classes(args.classes)
    sources = [load_dataset(args.src, format=args.format, layout=args.layout, classes=classes,
                            progress=progress)]
    sources += [load_dataset(src, classes=classes, progress=progress) for src in args.merge]
    for src in sources:
        if src.root.resolve() in args.out.resolve().parents:  # save_dataset allows it (lwb synth needs it)
            from workbench.errors import InputError

            raise InputError("output folder must lie outside the source dataset (inputs are never modified)",
                             file=args.out, field="out", value=str(src.root))
    ds, remapped = merge_datasets(*sources) if len(sources) > 1 else (sources[0], [])
    out = save_dataset(ds, args.out, format=args.to, image_mode=args.link, layout=args.out_layout,
                       if_exists=if_exists, progress=progress)
    print("\n".join(summary(ds, out, args.to, sources, remapped)))
    return 0
