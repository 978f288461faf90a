"""Run `lwb demo` (or `--quick`) and print its stage timings and headline figures against the goals.

    python benchmarks/demo_pipeline.py [--quick] [--out demo_out]

Goals: --quick in at most 3 minutes, the default run in at most 15; with the default run a
median position error from detector boxes of at most 10 cm on the 8 m x 6 m ward, a median heading
error of at most 2 degrees, and at least 95 % of the evaluation poses that see two or more whole
landmarks localized.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from workbench.app.demo import DemoSettings, run_demo


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("demo_out"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    start = time.perf_counter()
    result = run_demo(DemoSettings(out=args.out, quick=args.quick, seed=args.seed))
    wall = time.perf_counter() - start
    summary = json.loads((args.out / "demo_summary.json").read_text())
    print(f"\n{'stage':<80} {'seconds':>8}")
    for name, seconds in summary["stage_seconds"].items():
        print(f"{name[:80]:<80} {seconds:8.1f}")
    limit = 180 if args.quick else 900
    label = f"total (goal <= {limit} s)"
    print(f"{label:<80} {wall:8.1f}  {'PASS' if wall <= limit else 'MISS'}")
    print()
    for key, value in result.headline.items():
        print(f"{key:<60} {value}")
    print(f"report: {result.html}")


if __name__ == "__main__":
    main()
