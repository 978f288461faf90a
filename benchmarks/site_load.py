"""Site loading speed: seconds to read and check a generated site of N landmarks, and of one long wall.

Run: ``python benchmarks/site_load.py [--landmarks 250,1000,10000] [--wall-points 50000] [--repeat 3]``.
Goal: a site of 10,000 landmarks loads within 5 s. The site is a grid of landmarks one metre apart
between straight walls, in two rooms (every check has work to do); the wall case is 10 landmarks and
one wall of that many points. Each figure is the best of ``--repeat`` loads, YAML parsing included.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

GOAL_S = 5.0  # seconds for 10,000 landmarks


def site_text(n: int, wall_points: int = 0) -> str:
    side = int(n**0.5) + 1
    w = side + 2.0
    lines = ["name: big", "units: m", f"floor: {{width: {w}, depth: {w + 1}}}", "landmarks:"]
    lines += [
        f"  - {{class: c{i}, x: {1 + i % side}, y: {1 + i // side}, width: 0.3, depth: 0.3, height: 1}}"
        for i in range(n)
    ]
    lines.append("walls:")
    lines += [
        f"  - {{points: [[0.5, {r + 0.5}], [{w - 0.5}, {r + 0.5}]], thickness: 0.1}}" for r in range(side)
    ]
    if wall_points:
        pts = ", ".join(f"[{0.25 + (w - 0.5) * k / wall_points:.6f}, {w + 0.5}]" for k in range(wall_points))
        lines.append(f"  - {{points: [{pts}], thickness: 0.05}}")
    half = w / 2
    lines += [
        "rooms:",
        f"  - {{name: south, polygon: [[0, 0], [{w}, 0], [{w}, {half}], [0, {half}]]}}",
        f"  - {{name: north, polygon: [[0, {half}], [{w}, {half}], [{w}, {w + 1}], [0, {w + 1}]]}}",
    ]
    return "\n".join(lines) + "\n"


def seconds(path: Path, repeat: int) -> float:
    from workbench.core.site import load_site

    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        load_site(path)
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--landmarks", default="250,1000,10000")
    p.add_argument("--wall-points", type=int, default=50000)
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cases = [(int(n), 0) for n in a.landmarks.split(",")] + [(10, a.wall_points)]
        print(f"{'landmarks':>10} {'wall points':>12} {'seconds':>8}")
        for n, k in cases:
            path = Path(tmp) / f"site-{n}-{k}.yaml"
            path.write_text(site_text(n, k), encoding="utf-8")
            s = seconds(path, a.repeat)
            goal = f"  (goal {GOAL_S:g} s)" if n == 10000 else ""
            print(f"{n:>10} {k:>12} {s:>8.2f}{goal}")


if __name__ == "__main__":
    main()
