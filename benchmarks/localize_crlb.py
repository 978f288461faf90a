"""Monte Carlo: each trilateration solver's position error beside the Cramer-Rao bound, and its speed.

Random sites (an 8 m x 6 m floor, N landmarks of height 0.3-2 m at random places in the camera's
field of view, fully in the image) and random free poses; box heights and centres get
sigma_h = sigma_u = 1 px of Gaussian noise; "outlier" scales one detection's height by 1.3-1.5 or
0.5-0.7. The CRLB column is sqrt(mean tr CRLB) over the trials the solver answered (status ok):
``crlb_h`` from box heights alone
(what PixelMLE and the range-only solvers see), ``crlb_hb`` with the bearings too (RangeBearing).
Because a few narrow geometries dominate the mean of tr CRLB, ``norm`` also gives the per-trial
ratio sqrt(mean(err^2 / tr CRLB)): 1 for an efficient estimator, whatever the mix of geometries.
Speeds are CPU time on one core (best of three passes). Run::

    OMP_NUM_THREADS=1 python benchmarks/localize_crlb.py --trials 300
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from workbench.core.site import Landmark, Site
from workbench.localize.observations import Observation, SimulatedCamera, simulate_observations
from workbench.localize.solvers.registry import (
    LinearLS,
    PixelMLE,
    RangeBearing,
    Ransac,
    Region,
    ThreeCircles,
    linear_ls_batch,
)
from workbench.localize.solvers.uncertainty import ObservationModel, crlb, fisher_information

FX, CX, WIDTH, HEIGHT_PX = 525.0, 319.5, 640, 480  # the robot-cam preset
HALF_FOV = math.atan((WIDTH / 2) / FX) * 0.95
FLOOR = (8.0, 6.0)


def random_trial(n: int, rng: np.random.Generator) -> tuple[Site, tuple[float, float, float], np.ndarray,
                                                               np.ndarray]:
    """A site with ``n`` landmarks all in view of a random free pose."""
    while True:
        x, y = rng.uniform(0.3, FLOOR[0] - 0.3), rng.uniform(0.3, FLOOR[1] - 0.3)
        pose = (x, y, rng.uniform(-math.pi, math.pi))
        L, H = [], []
        for _ in range(400):
            p = rng.uniform((0.1, 0.1), (FLOOR[0] - 0.1, FLOOR[1] - 0.1))
            h = rng.uniform(0.3, 2.0)
            d = math.hypot(p[0] - pose[0], p[1] - pose[1])
            b = math.remainder(math.atan2(p[1] - pose[1], p[0] - pose[0]) - pose[2], 2 * math.pi)
            far_apart = all(math.hypot(*(p - q)) > 0.4 for q in L)
            if abs(b) < HALF_FOV and d > max(0.8, FX * h / (0.9 * HEIGHT_PX)) and far_apart:
                L.append(p)
                H.append(h)
                if len(L) == n:
                    break
        if len(L) == n:
            break
    L, H = np.array(L), np.array(H)
    lms = tuple(Landmark(f"lm{i}", float(x), float(y), 0.0, 0.3, 0.3, float(h)) for i, ((x, y), h) in
                enumerate(zip(L, H)))
    floor = np.array([[0, 0], [FLOOR[0], 0], [FLOOR[0], FLOOR[1]], [0, FLOOR[1]]], dtype=float)
    return Site("random", floor, lms), pose, L, H


def make_trials(n: int, trials: int, outlier: bool, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(trials):
        site, pose, L, H = random_trial(n, rng)
        obs = simulate_observations(L, H, pose, SimulatedCamera(focal_px=FX, fx=FX), rng=rng)
        if outlier:
            k = int(rng.integers(n))
            factor = rng.uniform(1.3, 1.5) if rng.random() < 0.5 else rng.uniform(0.5, 0.7)
            obs[k] = Observation(**{**obs[k].__dict__, "h_px": obs[k].h_px * factor})
        J_h = fisher_information(pose[:2], L, ObservationModel(fH=FX * H))
        J_hb = fisher_information(pose[:2], L, ObservationModel(fH=FX * H, fx=FX), heading=pose[2])
        out.append({"site": site, "pose": pose, "obs": obs, "L": L,
                    "crlb_h": np.trace(crlb(J_h)), "crlb_hb": np.trace(crlb(J_hb)[:2, :2]),
                    "crlb_th": crlb(J_hb)[2, 2]})
    return out


SOLVERS = {
    "linear_ls": lambda: LinearLS(),
    "linear_ls_nearest": lambda: LinearLS(reference="nearest"),
    "three_circles": lambda: ThreeCircles(),
    "region_1cm": lambda: Region(resolution=0.01),
    "pixel_mle": lambda: PixelMLE(),
    "range_bearing": lambda: RangeBearing(),
    "ransac_rb": lambda: Ransac(),
    "ransac_mle": lambda: Ransac(solver=PixelMLE()),
}
BOUND = {"pixel_mle": "crlb_h", "ransac_mle": "crlb_h", "range_bearing": "crlb_hb", "ransac_rb": "crlb_hb"}


def run_solver(name: str, trials: list[dict]) -> dict:
    errs, head, ok, bound, nees = [], [], 0, [], []
    key = BOUND.get(name, "crlb_h")
    best = math.inf
    for rep in range(3 if name in ("pixel_mle", "region_1cm") else 1):
        solver = SOLVERS[name]()
        t0 = time.process_time()
        fits = [solver.fit(t["obs"], t["site"]) and (solver.status_, solver.position_.copy(), solver.heading_)
                for t in trials]
        best = min(best, (time.process_time() - t0) / len(trials))
        if rep == 0:
            for t, (status, pos, hd) in zip(trials, fits):
                if status != "ok":
                    continue
                ok += 1
                bound.append(t[key])
                nees.append(((pos - t["pose"][:2]) ** 2).sum() / t[key])
                errs.append(math.hypot(*(pos - t["pose"][:2])))
                if hd is not None:
                    head.append(abs(math.remainder(hd - t["pose"][2], 2 * math.pi)))
    e = np.array(errs) if errs else np.array([np.nan])
    crlb_rms = math.sqrt(np.mean(bound)) if bound else math.nan
    rmse = math.sqrt(np.mean(e**2))
    row = {"ok": ok / len(trials), "crlb": crlb_rms, "ratio": rmse / crlb_rms,
           "norm": math.sqrt(np.mean(nees)) if nees else math.nan, "median": np.median(e), "rmse": rmse,
           "p95": np.percentile(e, 95), "per_s": 1 / best, "ms": best * 1e3}
    row["heading_rmse_deg"] = math.degrees(math.sqrt(np.mean(np.square(head)))) if head else None
    return row


def batched_linear_speed(trials: list[dict]) -> float:
    L = np.array([t["L"] for t in trials])
    D = np.array([[o.effective_range for o in t["obs"]] for t in trials])
    reps = max(1, 100_000 // len(trials))
    L, D = np.tile(L, (reps, 1, 1)), np.tile(D, (reps, 1))
    best = math.inf
    for _ in range(3):
        t0 = time.process_time()
        linear_ls_batch(L, D)
        best = min(best, time.process_time() - t0)
    return len(L) / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n", type=int, nargs="+", default=[3, 5, 8])
    args = ap.parse_args()
    results: dict[tuple[int, str], dict] = {}
    print(f"{args.trials} trials per row; sigma_h = sigma_u = 1 px; fx = {FX:g} px; errors in cm; "
          "ok = share of trials with status ok (errors over those)")
    header = (f"{'N':>2} {'data':<7} {'solver':<18} {'ok':>5} {'median':>7} {'rmse':>7} {'p95':>7} "
              f"{'crlb':>7} {'rmse/crlb':>9} {'norm':>5} {'head_deg':>8} {'poses/s':>9}")
    print(header)
    print("-" * len(header))
    for n in args.n:
        for cond in ("clean", "outlier"):
            trials = make_trials(n, args.trials, cond == "outlier", args.seed + 1000 * n)
            for name in SOLVERS:
                r = run_solver(name, trials)
                results[(n, cond, name)] = r
                hd = f"{r['heading_rmse_deg']:.3f}" if r["heading_rmse_deg"] is not None else "-"
                print(f"{n:>2} {cond:<7} {name:<18} {r['ok']:>5.2f} {100 * r['median']:>7.2f} "
                      f"{100 * r['rmse']:>7.2f} {100 * r['p95']:>7.2f} {100 * r['crlb']:>7.2f} "
                      f"{r['ratio']:>9.2f} {r['norm']:>5.2f} {hd:>8} {r['per_s']:>9.0f}")
            th = math.degrees(math.sqrt(np.mean([t["crlb_th"] for t in trials])))
            print(f"{'':>2} {cond:<7} {'(heading CRLB)':<18} {'':>5} {'':>7} {'':>7} {'':>7} {'':>7} {'':>9} "
                  f"{'':>5} {th:>8.3f}")
        lin = batched_linear_speed(make_trials(n, 200, False, args.seed))
        print(f"{n:>2} {'clean':<7} {'linear_ls_batch':<18} {'':>5} {'':>7} {'':>7} {'':>7} {'':>7} {'':>9} "
              f"{'':>5} {'':>8} {lin:>9.0f}")
        results[(n, "clean", "linear_ls_batch")] = {"per_s": lin}
    report_goals(results, args.n)


def report_goals(res: dict, ns: list[int]) -> None:
    print("\nGoals")
    checks = []
    for n in (k for k in ns if k >= 5):
        for name in ("pixel_mle", "range_bearing"):
            r, z = res[(n, "clean", name)]["ratio"], res[(n, "clean", name)]["norm"]
            checks.append((f"{name} RMSE <= 1.1 x CRLB, clean, N={n}", r <= 1.1, f"{r:.3f}x"))
            checks.append((f"{name} per-trial sqrt(mean err^2 / tr CRLB) <= 1.1, clean, N={n}", z <= 1.1,
                           f"{z:.3f}"))
        for name in ("ransac_rb", "ransac_mle"):
            a, b = res[(n, "outlier", name)]["p95"], res[(n, "clean", name)]["p95"]
            checks.append((f"{name} p95 outlier <= 2 x clean, N={n}", a <= 2 * b, f"{a / b:.2f}x"))
    n0 = 5 if 5 in ns else ns[0]
    mle = res[(n0, "clean", "pixel_mle")]["per_s"]
    checks.append((f"pixel_mle >= 2,000 poses/s (N={n0})", mle >= 2000, f"{mle:.0f}/s"))
    lin = min(res[(n, "clean", "linear_ls_batch")]["per_s"] for n in ns)
    checks.append(("linear_ls_batch >= 100,000 poses/s", lin >= 100_000, f"{lin:.0f}/s"))
    reg = max(res[(n, c, "region_1cm")]["ms"] for n in ns for c in ("clean", "outlier"))
    checks.append(("region 1 cm cells <= 20 ms/pose (worst row)", reg <= 20, f"{reg:.2f} ms"))
    for what, passed, value in checks:
        print(f"  [{'PASS' if passed else 'FAIL'}] {what}: {value}")


if __name__ == "__main__":
    main()
