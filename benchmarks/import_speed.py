"""Import + validate speed on generated LabelImg data (goal: 10,000 files in under 20 s).

    python benchmarks/import_speed.py --n 10000            # in a temporary folder, removed afterwards
    python benchmarks/import_speed.py --n 2000 --out /tmp/bench --keep --decode

Writes ``annotations/*.xml`` (LabelImg's format, with its absolute ``<path>``) beside ``images/*.jpg``
(small JPEGs of varying size, encoded once per size and then written as bytes, so that generating
is quick), with a few crafted problems (zero-area boxes, boxes past the border, grayscale images),
then times ``load_dataset`` (lenient) and ``validate`` (image headers only, no decoding; add
``--decode`` for a full decode) and prints a table. Also prints the machine's load average, since
other processes may share the CPU.
"""

from __future__ import annotations

import argparse
import io
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

XML = """<annotation>
\t<folder>images</folder>
\t<filename>{name}</filename>
\t<path>/home/annotator/site/images/{name}</path>
\t<source>
\t\t<database>Unknown</database>
\t</source>
\t<size>
\t\t<width>{w}</width>
\t\t<height>{h}</height>
\t\t<depth>{d}</depth>
\t</size>
\t<segmented>0</segmented>
{objects}</annotation>
"""
OBJECT = """\t<object>
\t\t<name>{name}</name>
\t\t<pose>Unspecified</pose>
\t\t<truncated>0</truncated>
\t\t<difficult>0</difficult>
\t\t<bndbox>
\t\t\t<xmin>{b[0]}</xmin>
\t\t\t<ymin>{b[1]}</ymin>
\t\t\t<xmax>{b[2]}</xmax>
\t\t\t<ymax>{b[3]}</ymax>
\t\t</bndbox>
\t</object>
"""
CLASSES = ("exit_sign", "fridge", "shelf", "sofa", "door")
SIZES = [(w, h) for w in (48, 64, 80, 96, 120, 160) for h in (36, 48, 64, 90)]


def encoded_jpegs(rng: np.random.Generator) -> dict[tuple[tuple[int, int], str], bytes]:
    """One small JPEG per (size, mode), encoded once."""
    out = {}
    for w, h in SIZES:
        pixels = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        for mode in ("RGB", "L"):
            buf = io.BytesIO()
            Image.fromarray(pixels).convert(mode).save(buf, format="JPEG", quality=70)
            out[(w, h), mode] = buf.getvalue()
    return out


def random_boxes(rng: np.random.Generator, w: int, h: int, k: int) -> list[tuple[int, int, int, int]]:
    boxes = []
    for _ in range(k):
        x1, y1 = int(rng.integers(1, w // 2)), int(rng.integers(1, h // 2))
        x2, y2 = int(rng.integers(x1 + 3, w + 1)), int(rng.integers(y1 + 3, h + 1))
        boxes.append((x1, y1, x2, y2))
    return boxes


def generate(root: Path, n: int, seed: int = 0) -> dict[str, int]:
    """Write ``n`` LabelImg files and their images under ``root``; return the crafted problem counts."""
    rng = np.random.default_rng(seed)
    jpegs = encoded_jpegs(rng)
    (root / "annotations").mkdir(parents=True, exist_ok=True)
    (root / "images").mkdir(parents=True, exist_ok=True)
    crafted = {"box_zero_area": 0, "box_outside_image": 0, "color_mode": 0, "objects": 0}
    for i in range(n):
        w, h = SIZES[int(rng.integers(len(SIZES)))]
        mode = "L" if i % 97 == 0 else "RGB"
        crafted["color_mode"] += mode == "L"
        boxes = random_boxes(rng, w, h, int(rng.integers(1, 5)))
        if i % 50 == 0:  # a click without a drag
            boxes.append((5, 5, 5, 5))
            crafted["box_zero_area"] += 1
        if i % 40 == 0:  # past the right border
            boxes.append((w // 2, 2, w + 7, h // 2))
            crafted["box_outside_image"] += 1
        crafted["objects"] += len(boxes)
        name = f"img_{i:06d}.jpg"
        objects = "".join(OBJECT.format(name=CLASSES[int(rng.integers(len(CLASSES)))], b=b) for b in boxes)
        (root / "images" / name).write_bytes(jpegs[(w, h), mode])
        xml = XML.format(name=name, w=w, h=h, d=1 if mode == "L" else 3, objects=objects)
        (root / "annotations" / f"img_{i:06d}.xml").write_text(xml, encoding="utf-8")
    return crafted


def table(rows: list[tuple[str, int, float]]) -> str:
    lines = [f"{'stage':<28} {'files':>7} {'seconds':>9} {'files/s':>9}", "-" * 56]
    for stage, files, seconds in rows:
        lines.append(f"{stage:<28} {files:>7} {seconds:>9.2f} {files / max(seconds, 1e-9):>9.0f}")
    return "\n".join(lines)


def run(root: Path, *, decode: bool, profile: bool) -> tuple[list[tuple[str, int, float]], object]:
    from workbench.datasets.findings import Findings
    from workbench.datasets.io import load_dataset
    from workbench.datasets.validation.validate import ValidateSettings, validate

    findings = Findings()
    t0 = time.perf_counter()
    ds = load_dataset(root, findings=findings)
    t1 = time.perf_counter()
    if profile:
        import cProfile
        import pstats

        prof = cProfile.Profile()
        report = prof.runcall(validate, ds, decode_images=decode)
        pstats.Stats(prof).sort_stats("cumulative").print_stats(15)
    else:
        report = validate(ds, ValidateSettings(decode_images=decode))
    t2 = time.perf_counter()
    n = len(ds)
    rows = [("load_dataset (lenient)", n, t1 - t0),
            ("validate (" + ("full decode" if decode else "headers") + ")", n, t2 - t1),
            ("import + validate", n, t2 - t0)]
    return rows, report


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=10_000, help="LabelImg files to generate")
    ap.add_argument("--out", type=Path, help="folder for the generated data (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep the generated data")
    ap.add_argument("--decode", action="store_true", help="also decode every image in full")
    ap.add_argument("--profile", action="store_true", help="cProfile the validate step")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    root = args.out or Path(tempfile.mkdtemp(prefix="lwb_import_speed_"))
    try:
        t0 = time.perf_counter()
        crafted = generate(root, args.n, args.seed)
        t_gen = time.perf_counter() - t0
        load_before = os.getloadavg()
        rows, report = run(root, decode=args.decode, profile=args.profile)
        load_after = os.getloadavg()
    finally:
        if not (args.keep or args.out):
            shutil.rmtree(root, ignore_errors=True)
    print(f"generated {args.n} LabelImg files + JPEGs in {t_gen:.1f} s under {root}")
    print(table(rows))
    counts = report.counts()
    print("found:", ", ".join(f"{k} {v}" for k, v in counts.items()) or "nothing")
    expected = {k: v for k, v in crafted.items() if k != "objects"}
    missed = {k: (counts.get(k, 0), v) for k, v in expected.items() if counts.get(k, 0) != v}
    print("crafted problems all found" if not missed else f"MISMATCH (found, crafted): {missed}")
    print(f"CPUs: {os.cpu_count()}, load average 1/5/15 min before {load_before[0]:.2f}/{load_before[1]:.2f}/"
          f"{load_before[2]:.2f}, after {load_after[0]:.2f}/{load_after[1]:.2f}/{load_after[2]:.2f}")
    total = rows[-1][2]
    goal = 20.0 * args.n / 10_000
    verdict = "met" if total < goal else "MISSED"
    print(f"goal: {args.n} files in under {goal:.1f} s -> {verdict} ({total:.2f} s)")
    return 0 if not missed else 1


if __name__ == "__main__":
    sys.exit(main())
