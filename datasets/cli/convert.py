"""``lwb convert SRC --to voc|yolo|coco OUT``: convert a dataset, copying or linking its images.

The handler imports the readers lazily so that ``lwb --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from workbench.core.errors import InputError

from ..layout import LAYOUTS as _READ_LAYOUTS
from ..layout import READ_FORMATS, WRITE_LAYOUTS
from .args import parse_classes  # one --classes rule for every command

FORMATS = ("voc", "yolo", "coco")  # written
LAYOUTS = tuple(_READ_LAYOUTS)  # read: every layout in datasets/layout.py's table
# --val-from: what a written data.yaml's `val:` names when the source has no validation split
# (Ultralytics refuses a data.yaml without one). The default, `train`, is what Ultralytics' own
# tutorial set does (coco128.yaml: `val: images/train2017`, the train images), with a warning that
# metrics on training images say little: a conversion then keeps every image in the split its
# source gave it, so the converted set is the source's, image for image, and converts back to it
# exactly. `split` makes a val split as `lwb split` would (--val of the train images, --seed),
# which takes those images out of training: the user's choice, never a conversion's side effect.
VAL_FROM = ("train", "split")

# what each note in Dataset.info["notes"] means, for the summary
_NOTE_TEXT = {
    "polygon_converted": "polygon rows converted to their bounding box",
    "size_from_header": "image sizes read from the image header (no size in the annotation)",
    "image_unlabeled": "images without an annotation file",
    "label_orphan": "label files without an image (left out)",
    "split_overlap": "images listed in more than one split (first split kept)",
    "split_id_without_annotation": "split-list ids without an annotation file (ignored)",
    "label_cache_ignored": "Ultralytics label caches (pickles) never read: the .txt labels were read",
    "cvat_shape_without_box": "CVAT tags and cuboids left out (no box)",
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
    p.add_argument("--format", choices=READ_FORMATS, help="format of SRC (default: detected)")
    p.add_argument("--layout", choices=LAYOUTS, help="folder layout of SRC (default: detected; see the "
                   "README's layout table)")
    p.add_argument(
        "--out-layout",
        choices=WRITE_LAYOUTS,
        help="folder layout of OUT (default: voc-devkit, ultralytics or coco)",
    )
    v = p.add_argument_group(
        "validation split", "Ultralytics needs a val split in data.yaml; when SRC has none (a COCO train "
        "set, a CVAT task), these say where it comes from")
    v.add_argument("--val-from", choices=VAL_FROM, default="train",
                   help="train (default): val names the train images, as Ultralytics' coco128 does, with a "
                        "warning; split: make a val split from the train images as lwb split does")
    v.add_argument("--val", type=float, default=0.1, metavar="FRACTION",
                   help="with --val-from split: the fraction of the train images for val (default 0.1)")
    v.add_argument("--seed", type=int, default=0, help="with --val-from split: the random seed (default 0)")
    p.add_argument("--classes", help="class order: comma-separated names or a file with one name per line")
    p.add_argument("--drop-empty-classes", action="store_true",
                   help="leave out the classes no object uses (Roboflow's unused category 0, its project "
                        "name), renumbering the classes after them; what is dropped is printed")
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
        help="OUT may hold an earlier output of lwb convert: replace it (only the files listed in its "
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


def summary(ds, out: Path, target: str, sources=None, remapped=()) -> list[str]:
    """The lines ``lwb convert`` prints: what was read, what was written, what was converted.

    ``sources``: the datasets ``ds`` was merged from (default: ``ds`` itself), ``remapped``: what
    :func:`~workbench.datasets.io.merge_datasets` said about their classes.
    """
    from ..findings import CODES, Severity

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


def _renamed_lines(ds, out: Path, target: str) -> list[str]:
    """What :func:`~workbench.datasets.io.save_dataset` renamed to keep the flat output's names unique."""
    from ..io import RENAMED_NAME, output_plan_for

    plan = output_plan_for(ds, target)
    if not plan.renamed:
        return []
    return [f"  {len(plan.renamed)} images renamed, their file names clashing in the flat output folders "
            f"({plan.summary()}): listed in {out / RENAMED_NAME}"]


def _val_split(ds, args: argparse.Namespace, progress: bool):
    """``ds`` (splits named as written: valid -> val) and the summary lines about its val split."""
    from ..io import add_val_split, canonical_splits

    ds = canonical_splits(ds)
    if "val" in ds.splits:
        kept = ["  --val-from split: the source has a val split, kept as it is"]
        return ds, kept if args.val_from == "split" else []
    if args.val_from == "split":
        if not 0.0 < args.val < 1.0:
            raise InputError("--val must lie strictly between 0 and 1", field="--val", value=args.val)
        ds = add_val_split(ds, val=args.val, seed=args.seed, progress=progress)
        n = len(ds.subset("val"))
        return ds, [f"  no validation split in the source: {n} of the train images moved to val, as lwb "
                    f"split does (--val {args.val:g}, seed {args.seed})"]
    if args.to != "yolo":
        return ds, []
    from ..formats.yolo import yaml_splits

    _, notes = yaml_splits(ds.splits)
    if not ds.splits:
        notes = ["the source is not split: data.yaml's train and val name the same images (`--val-from "
                 "split` or `lwb split` makes a val split)"]
    return ds, [f"  warning: {n}" for n in notes]


def _run(args: argparse.Namespace) -> int:
    from ..io import merge_datasets, save_dataset

    if_exists = "replace" if args.overwrite else "fail"
    progress = not args.quiet
    classes = parse_classes(args.classes)
    from ..validation.write_checks import FindingsError, check_for_writing, refuse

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

            raise InputError("output folder must lie outside the source dataset (inputs are never modified)",
                             file=args.out, field="out", value=str(src.root))
    ds, remapped = merge_datasets(*sources) if len(sources) > 1 else (sources[0], [])
    ds, class_lines = _empty_classes(ds, drop=args.drop_empty_classes)
    ds, val_lines = _val_split(ds, args, progress)
    out = save_dataset(ds, args.out, format=args.to, image_mode=args.link, layout=args.out_layout,
                       if_exists=if_exists, progress=progress)
    val_lines += _renamed_lines(ds, out, args.to)
    print("\n".join(summary(ds, out, args.to, sources, remapped) + val_lines))
    if class_lines:
        print("\n".join(class_lines))
    for c in checked:
        print("\n".join(c.summary_lines()))
    linked = sum(c.linked_images for c in checked)
    if linked:
        print(f"  {linked} images are symbolic links leading outside the source folder (followed; "
              "--no-follow-symlinks refuses them)")
    return 0


def _empty_classes(ds, *, drop: bool):
    """``--drop-empty-classes``: the dataset without the classes no object uses, and the summary lines
    (what was dropped and renumbered; without the flag, which ones are kept)."""
    from ..categories import describe_class, drop_empty_classes, empty_classes

    if drop:
        ds, messages = drop_empty_classes(ds)
        return ds, [f"  {m}" for m in messages]
    empty = empty_classes(ds) if ds.images else []
    if not empty:
        return ds, []
    names = ", ".join(describe_class(ds, c) for c in empty[:5]) + (" ..." if len(empty) > 5 else "")
    one = len(empty) == 1
    return ds, [f"  {len(empty)} class{'' if one else 'es'} with no objects kept: {names} "
                f"(--drop-empty-classes leaves {'it' if one else 'them'} out)"]
