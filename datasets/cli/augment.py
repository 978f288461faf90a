"""``lwb augment`` (K augmented copies of a dataset, with a manifest) and ``lwb preview`` (a picture).

Handlers import albumentations, OpenCV and the dataset readers lazily so that ``lwb --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from workbench.core.errors import ConfigError

from .args import image_problem, parse_classes, warn_unreadable
from .convert import add_write_check_args

FORMATS = ("voc", "yolo", "coco")
PRESETS = ("none", "light", "medium", "heavy", "photometric")  # == augment.PRESETS (checked by a test)


def register(sub: argparse._SubParsersAction) -> None:
    _register_augment(sub)
    _register_preview(sub)


def _add_source_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", metavar="DATASET", help="dataset folder (VOC, YOLO, COCO; layout detected)")
    p.add_argument("--format", choices=FORMATS, help="annotation format of DATASET (default: detected)")
    p.add_argument("--classes", help="class list: comma-separated names or a file with one name per line")


def _register_augment(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "augment",
        help="write K box-aware augmented copies of every image, with a manifest",
        description="Write K augmented variants of every image of DATASET to OUT (albumentations, boxes "
        "clipped and filtered by visibility) and OUT/augment_manifest.json with the seed and the "
        "transforms applied to each output image. The source is never modified. Presets light, medium and "
        "heavy rescale and so change box heights; use photometric for data that calibrates ranging.",
    )
    _add_source_args(p)
    p.add_argument("out", metavar="OUT", type=Path, help="output folder (outside DATASET)")
    p.add_argument("--copies", "-k", type=int, required=True, metavar="K", help="variants per image")
    p.add_argument("--preset", choices=PRESETS, help="augmentation preset (default: light)")
    p.add_argument("--pipeline", type=Path, metavar="FILE",
                   help="your own albumentations pipeline: .yaml/.json (A.save) or .py defining build()")
    p.add_argument("--no-flip", nargs="+", default=[], metavar="CLASS",
                   help="classes whose meaning depends on side: images holding one are never mirrored "
                        "(names: comma- or space-separated; put DATASET and OUT before the flag)")
    p.add_argument("--min-visibility", type=float, default=0.3,
                   help="drop a box that keeps less than this fraction of its area (default: 0.3)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same output)")
    p.add_argument("--to", choices=FORMATS, help="output format (default: the source's)")
    p.add_argument("--keep-original", action="store_true", help="also write the unaugmented images")
    add_write_check_args(p)
    p.add_argument("--overwrite", action="store_true",
                   help="OUT may hold an earlier output of lwb augment: replace it (only files listed in "
                        "its manifest; a folder holding others is refused)")
    p.add_argument("--no-follow-symlinks", action="store_true",
                   help="refuse images that are symbolic links leading outside DATASET (by default a link "
                        "to a real image is followed and counted)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_augment)


def _register_preview(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "preview",
        help="draw a grid of images with their boxes and class names (PNG)",
        description="Draw N images of DATASET (drawn by --seed) with their boxes, one colour per class, "
        "and write the grid to OUT (.png or .jpg) atomically. --augment shows them augmented.",
    )
    _add_source_args(p)
    p.add_argument("out", metavar="OUT.png", type=Path, help="picture to write (.png, .jpg)")
    p.add_argument("--n", type=int, default=16, help="number of images (default: 16)")
    p.add_argument("--cols", type=int, default=4, help="columns of the grid (default: 4)")
    p.add_argument("--tile", type=int, default=256, help="tile size in pixels (default: 256)")
    p.add_argument("--seed", type=int, default=0, help="which images, and the augmentation seed")
    p.add_argument("--augment", metavar="PRESET|FILE",
                   help=f"show the images augmented: a preset ({', '.join(PRESETS)}) or a pipeline file")
    p.add_argument("--no-flip", nargs="+", default=[], metavar="CLASS",
                   help="as for lwb augment (put DATASET and OUT before the flag)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing file at OUT")
    p.set_defaults(func=_run_preview, file_outputs=("out",))


def _load(args: argparse.Namespace, *, lenient: bool):
    from ..findings import Findings
    from ..io import load_dataset

    findings = Findings() if lenient else None
    classes = parse_classes(args.classes)
    ds = load_dataset(args.dataset, format=args.format, classes=classes, findings=findings,
                      progress=not getattr(args, "quiet", True))
    if findings is not None and len(findings):
        print(f"lwb {args.command}: note: {len(findings)} finding(s) while reading; "
              f"run lwb validate {args.dataset} for the list", file=sys.stderr)
    return ds


def _names(values: list[str]) -> list[str]:
    return [name for value in values for name in value.split(",") if name]


def _run_augment(args: argparse.Namespace) -> int:
    from ..augmentation.augmenter import Augmenter
    from ..augmentation.dataset import AugmentSettings, augment_dataset

    if args.preset and args.pipeline:
        raise ConfigError("give --preset or --pipeline, not both", field="--pipeline",
                          value=str(args.pipeline))
    from ..io import check_out_folder

    if_exists = "replace" if args.overwrite else "fail"
    check_out_folder(args.out, if_exists, "augment")  # before the augmentation, not after it
    from ..validation.write_checks import FindingsError, check_for_writing, refuse

    try:  # lwb validate's checks: a fatal finding stops here, before any image is augmented
        checked = check_for_writing(args.dataset, format=args.format, classes=parse_classes(args.classes),
                                    fix=args.fix, skip_invalid=args.skip_invalid,
                                    follow_symlinks=not args.no_follow_symlinks, progress=not args.quiet)
    except FindingsError as exc:
        return refuse(exc, args.command)
    ds = checked.dataset
    linked = checked.linked_images
    augmenter = Augmenter(str(args.pipeline) if args.pipeline else (args.preset or "light"),
                          classes=ds.classes, no_flip_classes=_names(args.no_flip),
                          min_visibility=args.min_visibility)
    settings = AugmentSettings(copies=args.copies, seed=args.seed, format=args.to,
                               keep_original=args.keep_original, progress=not args.quiet, if_exists=if_exists)
    manifest = augment_dataset(ds, args.out, augmenter, settings)
    n_in = sum(e["objects_in"] for e in manifest["images"])
    n_out = sum(e["objects_out"] for e in manifest["images"])
    print(f"wrote {len(manifest['images'])} augmented images ({n_out} of {n_in} boxes kept) as "
          f"{manifest['format']} to {manifest['output']}; manifest: augment_manifest.json")
    if checked.summary_lines():
        print("\n".join(checked.summary_lines()))
    if linked:
        print(f"  {linked} images are symbolic links leading outside {ds.root} (followed; "
              "--no-follow-symlinks refuses them)")
    if manifest["skipped_images"]:
        unreadable = manifest["skipped_images"]
        warn_unreadable("augment", [image_problem(e["file"], e["reason"]) for e in unreadable],
                        "left out (listed in the manifest under skipped_images)")
        n = len(unreadable)
        print(f"  {n} image{'s' if n != 1 else ''} could not be decoded and {'were' if n != 1 else 'was'} "
              "left out (named above)")
    if manifest["skipped_objects"]:
        print(f"lwb augment: warning: {len(manifest['skipped_objects'])} object(s) with no area inside their "
              "image were left out (listed in the manifest under skipped_objects)", file=sys.stderr)
    if not augmenter.preserves_box_heights:
        print("note: this pipeline changes box heights; do not use its output to calibrate ranging "
              "(use --preset photometric)", file=sys.stderr)
    return 0


def _run_preview(args: argparse.Namespace) -> int:
    from ..augmentation.augmenter import Augmenter
    from ..preview import render_preview

    ds = _load(args, lenient=True)
    augment = None
    if args.augment:
        augment = Augmenter(args.augment, classes=ds.classes, no_flip_classes=_names(args.no_flip))

    skipped: list[tuple[str, str]] = []
    grid = render_preview(ds, args.out, n=args.n, cols=args.cols, seed=args.seed, augment=augment,
                          tile=args.tile, skipped=skipped)
    warn_unreadable("preview", [image_problem(path, why) for path, why in skipped], "not shown")
    shown = min(args.n, len(ds) - len(skipped))
    print(f"wrote {args.out} ({grid.shape[1]}x{grid.shape[0]}, {shown} of {len(ds)} images"
          + (f"; {len(skipped)} unreadable image{'s' if len(skipped) != 1 else ''} not shown, named above)"
             if skipped else ")"))
    return 0
