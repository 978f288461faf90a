"""``lwb stats SRC`` (tables, histograms, near-duplicates) and ``lwb split SRC OUT`` (train/val/test lists).

Handlers import the heavy modules (pandas, OpenCV, matplotlib) lazily so that ``lwb --help`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from workbench.core.errors import InputError

from ..layout import LAYOUTS, READ_FORMATS
from .args import image_problem, parse_classes, warn_unreadable

DEFAULT_MAX_DISTANCE = 10  # dedup.DEFAULT_MAX_DISTANCE (a test keeps them equal); dedup imports numpy
_MAX_CLUSTERS_SHOWN = 20


def _source_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("src", metavar="SRC", help="dataset folder: VOC devkit, annotations/+images/, YOLO, COCO")
    p.add_argument("--format", choices=READ_FORMATS, help="annotation format (default: detected)")
    p.add_argument("--layout", choices=list(LAYOUTS), help="folder layout (default: detected)")
    p.add_argument("--classes", help="class list: comma-separated names or a file with one name per line")


def _dedup_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-dedup", action="store_true", help="do not hash images for near-duplicates")
    p.add_argument("--max-distance", type=int, default=DEFAULT_MAX_DISTANCE, metavar="BITS",
                   help=f"pHash bits (of 64) near-duplicates may differ by (default {DEFAULT_MAX_DISTANCE})")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "stats",
        help="per class and per split counts, box sizes, empty images, near-duplicates",
        description="Describe SRC: per class instances and images, box width/height/area (pixels and "
        "relative to the image), aspect ratio and empty images, for the whole set and per split; "
        "near-duplicate images by perceptual hash. With --out, also CSV/JSON tables and PNG histograms.",
    )
    _source_arguments(p)
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="write per_class.csv, per_split.csv, boxes.csv, images.csv, stats.json, "
                        "near_duplicates.csv and hist_{width,height,area,aspect}.png here (a rerun "
                        "replaces its own earlier output, nothing else)")
    p.add_argument("--bins", type=int, default=30, help="histogram bins (default 30)")
    _dedup_arguments(p)
    p.set_defaults(func=_run_stats)

    p = sub.add_parser(
        "split",
        help="split into train/val(/test) lists: data.yaml and VOC ImageSets, images not copied",
        description="Assign every image of SRC to train, val and (with --test) test, keeping near-duplicate "
        "images and images of one group (--group) together and every class with 2 images in val (3: in "
        "test). Writes OUT/data.yaml with train.txt/val.txt/test.txt (absolute image paths), "
        "OUT/ImageSets/Main/*.txt, OUT/split_summary.csv and OUT/assignments.csv. SRC is not modified.",
    )
    _source_arguments(p)
    p.add_argument("out", metavar="OUT", type=Path,
                   help="output folder (outside SRC; a rerun replaces its own earlier output, nothing else)")
    p.add_argument("--val", type=float, default=0.1, help="fraction of images for val (default 0.1)")
    p.add_argument("--test", type=float, default=0.0, help="fraction of images for test (default 0)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0); same seed, same split")
    p.add_argument("--group", metavar="KEY",
                   help="keep images sharing KEY in one split: 'folder' (parent folder of the image) or the "
                        "name of an image attribute (e.g. a capture session)")
    _dedup_arguments(p)
    p.set_defaults(func=_run_split)


def _load(args: argparse.Namespace, *, lenient: bool):
    from ..findings import Findings
    from ..io import load_dataset

    findings = Findings() if lenient else None
    ds = load_dataset(args.src, format=args.format, layout=args.layout, classes=parse_classes(args.classes),
                      findings=findings, progress=not args.quiet)
    if findings and findings.fatal and not ds.images:  # nothing read: an error, not a table of zeros

        first = findings.fatal[0]
        raise InputError(f"no image could be read; the first of {len(findings.fatal)} fatal problems: "
                         f"{first.message}", file=first.file, field=first.field, value=first.value,
                         show_value=first.value is not None)
    if findings:
        codes = ", ".join(f"{code} x{n}" for code, n in sorted(findings.by_code().items()))
        print(f"note: {len(findings)} problems while reading ({codes}); `lwb validate {args.src}` lists them")
    return ds


_IMAGE_CODES = ("image_missing", "image_undecodable")


def _load_skipping_images(args: argparse.Namespace):
    """The dataset, strict about annotations, and the images the reader could not read, left out
    (``(file, code, reason)``): one unreadable image must not stop the command."""
    from ..findings import Findings, Severity
    from ..io import load_dataset

    findings = Findings()
    ds = load_dataset(args.src, format=args.format, layout=args.layout, classes=parse_classes(args.classes),
                      findings=findings, progress=not args.quiet)
    for f in findings:  # what strict reading raises, but for images
        if f.severity is Severity.FATAL and f.code not in _IMAGE_CODES:
            where = f.field if f.object_index is None else f"object[{f.object_index}].{f.field or ''}"
            where = where.rstrip(".") if where else None
            raise InputError(f.message, file=f.file, field=where, value=f.value,
                             show_value=f.value is not None)
    skipped = [(str(f.file), f.code, f"{f.message} ({f.value})" if f.value is not None else f.message)
               for f in findings if f.code in _IMAGE_CODES]
    return ds, skipped


def _print_clusters(stats, max_distance: int) -> None:
    clusters = stats.near_duplicates
    n_images = sum(len(c) for c in clusters)
    print(f"\nnear-duplicates (pHash within {max_distance} bits): {len(clusters)} clusters, "
          f"{n_images} images")
    split_of = dict(zip(stats.images["image"], stats.images["split"]))
    for k, cluster in enumerate(clusters[:_MAX_CLUSTERS_SHOWN]):
        splits = sorted({str(split_of.get(p)) for p in cluster})
        leak = f"   <- across splits {'/'.join(splits)}: leakage" if len(splits) > 1 else ""
        print(f"  [{k}] " + "  ".join(cluster) + leak)
    if len(clusters) > _MAX_CLUSTERS_SHOWN:
        print(f"  ... {len(clusters) - _MAX_CLUSTERS_SHOWN} more (see near_duplicates.csv with --out)")


def _run_stats(args: argparse.Namespace) -> int:
    import dataclasses

    import pandas as pd

    from workbench.core.output_folders import check_output_folder

    from ..dedup import cluster_hashes, hash_dataset
    from ..stats import compute_stats, format_table, write_stats

    if args.out is not None:  # before the hashing: a rerun replaces its own output, and nothing else
        check_output_folder(args.out, overwrite=True, command="stats")
    ds = _load(args, lenient=True)
    stats = compute_stats(ds)
    if not args.no_dedup:
        hashes, unhashed = hash_dataset(ds, skip_unreadable=True, progress=not args.quiet)
        clusters = cluster_hashes(hashes, max_distance=args.max_distance)
        stats = dataclasses.replace(stats, near_duplicates=clusters, unhashed=unhashed)
    with pd.option_context("display.width", 200, "display.max_rows", 500, "display.max_columns", 20):
        print(f"{ds.root}: {len(ds)} images, {ds.num_objects} objects, {len(ds.classes)} classes "
              f"({ds.format})\n")
        print(format_table(stats))
    if stats.near_duplicates is not None:
        _print_clusters(stats, args.max_distance)
        if stats.unhashed:
            print(f"  {len(stats.unhashed)} images could not be read and were not hashed: "
                  + ", ".join(stats.unhashed[:5]) + (" ..." if len(stats.unhashed) > 5 else ""))
    if args.out is not None:
        from workbench.core.output_folders import output_folder

        with output_folder(args.out, overwrite=True, command="stats") as build:  # replaces only its own
            written = write_stats(stats, build, bins=args.bins)
        print(f"\n{len(written)} files written to {args.out}")
    return 0


def _run_split(args: argparse.Namespace) -> int:
    import pandas as pd

    from workbench.core.output_folders import check_output_folder

    from ..dedup import hash_dataset
    from ..split import SplitSettings, split_dataset, split_summary, write_split

    check_output_folder(args.out, overwrite=True, command="split")  # before the hashing, not after it
    ds, skipped = _load_skipping_images(args)
    hashes = None
    if not args.no_dedup and ds.images:  # the one step that decodes the images
        errors: dict[str, str] = {}
        hashes, unreadable = hash_dataset(ds, skip_unreadable=True, progress=not args.quiet, errors=errors)
        skipped += [image_problem(ds.root / rel, errors[rel]) for rel in unreadable]
        left_out = set(unreadable)
        ds = ds.with_images(im for im in ds.images if im.path not in left_out)
    warn_unreadable("split", skipped, "left out of the split")
    settings = SplitSettings(val=args.val, test=args.test, seed=args.seed, group_key=args.group,
                             dedup=not args.no_dedup, max_distance=args.max_distance)
    out = split_dataset(ds, settings, hashes=hashes, progress=not args.quiet)
    from workbench.core.output_folders import output_folder

    with output_folder(args.out, overwrite=True, command="split") as build:  # replaces only its own
        write_split(out, build)
    info = out.info["split"]
    with pd.option_context("display.width", 200, "display.max_rows", 500, "display.max_columns", 20):
        print(split_summary(out).to_string(index=False))
    print(f"\n{len(out)} images in {info['groups']} groups; seed {args.seed}; "
          f"{len(info['near_duplicate_clusters'])} near-duplicate clusters kept together"
          + ("" if args.group is None else f"; grouped by {args.group!r}")
          + (f"; {len(skipped)} unreadable image{'s' if len(skipped) != 1 else ''} left out (named above)"
             if skipped else ""))
    for item in info["limited_by_grouping"]:
        print(f"warning: class {item['class']!r} has {item['images']} images but they lie in "
              f"{item['groups']} group(s): it cannot be in {', '.join(item['missing_from'])}")
    for name, asked in (("val", args.val), ("test", args.test)):
        got = info["fractions"].get(name, 0.0)
        if asked > 0 and abs(got - asked) > 0.05:  # few or very uneven groups: say so, do not hide it
            print(f"warning: {name} holds {got:.1%} of the images, not {asked:.0%}: the {info['groups']} "
                  "groups (near-duplicates, --group) allow no closer split")
    for item in info["unmet"]:
        print(f"warning: no assignment of groups puts class {item['class']!r} in {item['split']} "
              "while keeping the other classes' coverage")
    if ds.format != "yolo":
        print(f"note: {ds.format} source: Ultralytics finds labels by replacing /images/ with /labels/ in "
              "each listed path; run `lwb convert --to yolo` first to train on data.yaml with Ultralytics")
    print(f"split written to {args.out} (data.yaml, train/val/test lists, ImageSets/Main, split_summary.csv)")
    return 0
