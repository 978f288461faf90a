"""Pose evaluation: estimated poses against the truth, per solver, and the figures the
relative-coordinate paper and the Salas Pacheco thesis report.

Both CSVs are in the site's units (errors come out in them too): the estimates as ``lwb localize``
writes them (``image, solver, x, y, heading_deg, status, ...``), the truth with ``image, x, y`` and
optionally ``heading_deg``. Per solver: success rate (status ``ok`` among the truth images), mean,
median, p90, max and RMS position error over the successful estimates, the heading error (wrapped to
[-180, 180) degrees, absolute) where both sides have one, and the two reference works' mean
Euclidean position error, which they computed over every estimate they had (here: every finite one, whatever
its status). With a ranges table (``image, landmark, range`` and ``true_range``, or a site to compute
the true ranges from the truth poses) also the distance mean absolute percentage error (MAPE) they
report for ranging.

Images pair by name: exactly, else by file name, else by file stem (``lwb localize --annotations``
names images by their path in the dataset, ``JPEGImages/a.jpg``, the renderer's poses.csv by file
name, ``a.jpg``), as long as that name is unique among the truth rows. When no estimate pairs with
any truth row, that is an error, not an empty table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from workbench.core.errors import InputError
from workbench.core.io_utils import atomic_open
from workbench.core.plotting import subplots
from workbench.core.site import Site

from .io import read_poses_csv
from .tracking.trajectory import T_MAX_DIFF, is_trajectory_file, read_trajectory
from .tracking.trajectory_metrics import evaluate_trajectory
from .tracking.truth import is_timestamped_truth, read_truth_trajectory

METRIC_COLUMNS = (
    "solver", "n_images", "n_estimates", "n_ok", "success_rate", "mean", "median", "p90", "max", "rmse",
    "heading_n", "heading_mean_deg", "heading_median_deg", "heading_p90_deg", "heading_max_deg",
    "mean_euclidean_all",
)


@dataclass(frozen=True)
class PoseEvaluation:
    """``metrics``: one dict per solver (:data:`METRIC_COLUMNS`); ``errors``: one dict per estimate."""

    metrics: list[dict[str, Any]]
    errors: list[dict[str, Any]]
    range_mape_pct: float | None = None
    n_ranges: int = 0
    unmatched: list[str] = field(default_factory=list)
    units: str = ""


def _value(row: Mapping[str, str], key: str, i: int, file: str) -> float:
    text = row.get(key, "")
    if text == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise InputError("must be a number", file=file, field=f"row {i}: {key}", value=text) from None


def wrap_degrees(a: float) -> float:
    """An angle difference to [-180, 180) degrees."""
    return (a + 180.0) % 360.0 - 180.0


def _stats(values: Sequence[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {k: math.nan for k in ("mean", "median", "p90", "max", "rmse")}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
            "max": float(v.max()), "rmse": float(np.sqrt(np.mean(v**2)))}


def _name_forms(image: str) -> tuple[str, str]:
    p = PurePosixPath(image.replace("\\", "/"))
    return p.name, p.stem


class ImageMatcher:
    """Pairs an estimate's image name with a truth row: exact, else file name, else stem (if unique)."""

    def __init__(self, truth_images: Sequence[str]) -> None:
        self.exact = set(truth_images)
        by_name: dict[str, list[str]] = {}
        by_stem: dict[str, list[str]] = {}
        for t in truth_images:
            name, stem = _name_forms(t)
            by_name.setdefault(name, []).append(t)
            by_stem.setdefault(stem, []).append(t)
        self.by_name = {k: v[0] for k, v in by_name.items() if len(v) == 1}
        self.by_stem = {k: v[0] for k, v in by_stem.items() if len(v) == 1}

    def __call__(self, image: str) -> str | None:
        if image in self.exact:
            return image
        name, stem = _name_forms(image)
        return self.by_name.get(name) or self.by_stem.get(stem)


def pose_errors(
    estimates: Sequence[Mapping[str, str]], truth: Mapping[str, Mapping[str, float]], est_file: str
) -> tuple[list[dict[str, Any]], list[str]]:
    """Per-estimate errors against ``truth`` (``{image: {x, y, heading_deg}}``), and unmatched images.

    Images pair as :class:`ImageMatcher` says; the errors keep the estimate's image name.
    """
    rows, unmatched = [], []
    match = ImageMatcher(list(truth))
    for i, row in enumerate(estimates, start=2):
        image = row["image"]
        key = match(image)
        if key is None:
            unmatched.append(image)
            continue
        t = truth[key]
        x, y = _value(row, "x", i, est_file), _value(row, "y", i, est_file)
        h = _value(row, "heading_deg", i, est_file)
        err = math.hypot(x - t["x"], y - t["y"])
        herr = abs(wrap_degrees(h - t["heading_deg"]))
        rows.append({"image": image, "solver": row.get("solver", "") or "-", "status": row.get("status", "ok")
                     or "ok", "error": err, "heading_error_deg": herr})
    return rows, unmatched


def summarize(errors: Sequence[Mapping[str, Any]], n_images: int) -> list[dict[str, Any]]:
    """One metrics dict per solver, in order of first appearance."""
    out = []
    for solver in dict.fromkeys(e["solver"] for e in errors):
        mine = [e for e in errors if e["solver"] == solver]
        ok = [e for e in mine if e["status"] == "ok" and math.isfinite(e["error"])]
        heading = [e["heading_error_deg"] for e in ok if math.isfinite(e["heading_error_deg"])]
        hs = _stats(heading)
        finite = [e["error"] for e in mine if math.isfinite(e["error"])]
        out.append({
            "solver": solver, "n_images": n_images, "n_estimates": len(mine), "n_ok": len(ok),
            "success_rate": len(ok) / n_images if n_images else math.nan,
            **_stats([e["error"] for e in ok]),
            "heading_n": len(heading), "heading_mean_deg": hs["mean"], "heading_median_deg": hs["median"],
            "heading_p90_deg": hs["p90"], "heading_max_deg": hs["max"],
            "mean_euclidean_all": float(np.mean(finite)) if finite else math.nan,
        })
    return out


def range_mape(
    ranges: Sequence[Mapping[str, str]], file: str, *, truth: Mapping[str, Mapping[str, float]] | None = None,
    site: Site | None = None,
) -> tuple[float | None, int]:
    """Distance MAPE (%) over ungated rows: against ``true_range``, else the truth pose and the site."""
    pct = []
    match = ImageMatcher(list(truth or {}))
    for i, row in enumerate(ranges, start=2):
        if row.get("gated"):
            continue
        r = _value(row, "range", i, file)
        t = _value(row, "true_range", i, file) if "true_range" in row else math.nan
        key = match(row["image"]) if truth else None
        if not math.isfinite(t) and truth is not None and site is not None and key is not None:
            site.require_unique_classes("true ranges from a ranges table (rows name landmarks by class)",
                                        "give a true_range column")
            lm = site.landmark(row["landmark"]) if row["landmark"] in site.classes else None
            if lm is None:
                raise InputError(f"is not a landmark of site {site.name!r}", file=file,
                                 field=f"row {i}: landmark", value=row["landmark"])
            p = truth[key]
            t = math.hypot(p["x"] * site.scale - lm.x, p["y"] * site.scale - lm.y) / site.scale
        if math.isfinite(r) and math.isfinite(t) and t > 0:
            pct.append(abs(r - t) / t * 100)
    return (float(np.mean(pct)) if pct else None), len(pct)


def read_truth(path: str | Path) -> dict[str, dict[str, float]]:
    file = str(path)
    rows = read_poses_csv(path, required=("image", "x", "y"))
    truth = {}
    for i, row in enumerate(rows, start=2):
        x, y = _value(row, "x", i, file), _value(row, "y", i, file)
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InputError("must be a number", file=file, field=f"row {i}: x/y", value=(row["x"], row["y"]))
        truth[row["image"]] = {"x": x, "y": y, "heading_deg": _value(row, "heading_deg", i, file)}
    return truth


def evaluate_poses(
    estimates: str | Path, truth: str | Path, *, ranges: str | Path | None = None, site: Site | None = None
) -> PoseEvaluation:
    """Evaluate an estimates CSV against a truth CSV (module docstring), optionally with a ranges CSV."""
    t = read_truth(truth)
    est = read_poses_csv(estimates, required=("image", "x", "y"))
    errors, unmatched = pose_errors(est, t, str(estimates))
    if est and not errors:
        shown = ", ".join(repr(r["image"]) for r in est[:2])
        raise InputError(
            f"none of its {len(est)} rows names an image of the truth {truth} (by path, file name or "
            f"stem): estimates name e.g. {shown}, the truth {', '.join(repr(k) for k in list(t)[:2])}",
            file=str(estimates), field="image", show_value=False,
        )
    mape, n = (None, 0)
    if ranges is not None:
        rows = read_poses_csv(ranges, required=("image", "landmark", "range"))
        if "true_range" not in (rows[0] if rows else {}) and site is None:
            raise InputError("has no true_range column: give the site to compute true ranges from the truth",
                             file=str(ranges), field="true_range", show_value=False)
        mape, n = range_mape(rows, str(ranges), truth=t, site=site)
    return PoseEvaluation(summarize(errors, len(t)), errors, mape, n, sorted(set(unmatched)),
                          site.units if site else "")


def plot_error_cdf(evaluation: PoseEvaluation, path: str | Path) -> Path:
    """Empirical CDF of the position error of each solver's successful estimates (PNG)."""
    fig, ax = subplots(figsize=(6, 4), dpi=120)
    curves = {m["solver"]: np.sort([r["error"] for r in evaluation.errors if r["solver"] == m["solver"]
                                    and r["status"] == "ok" and math.isfinite(r["error"])])
              for m in evaluation.metrics}
    every = np.concatenate([*curves.values(), np.zeros(0)])
    positive = every[every > 0]
    # one estimate far off (a wrong mirror, a false detection) would squash every other curve into the
    # left edge of a linear axis
    log = positive.size > 1 and positive.max() > 20 * np.median(positive)
    for m in evaluation.metrics:
        e = curves[m["solver"]]
        if e.size:
            if log:
                e = np.maximum(e, positive.min())
            # success rate caps the curve: failures never reach any error level
            ax.step(e, np.arange(1, e.size + 1) / m["n_images"], where="post", label=m["solver"])
    if log:
        ax.set_xscale("log")
    ax.set_xlabel(f"position error ({evaluation.units or 'site units'}{', log scale' if log else ''})")
    ax.set_ylabel("fraction of images")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png")
    return Path(path)


# --- trajectories ----------------------------------------------------------------------------


def is_trajectory_pair(estimates: str | Path, truth: str | Path) -> bool:
    """Whether ``estimates`` is a trajectory (TUM, or a CSV with ``time``) to be matched by time with a
    timestamped truth (``time`` or ``frame``): :func:`evaluate_trajectory_files` evaluates such a pair."""
    return is_trajectory_file(estimates) and is_timestamped_truth(truth)


def evaluate_trajectory_files(
    estimates: str | Path, truth: str | Path, *, site: Site | None = None, fps: float | None = None,
    kidnaps: Sequence[float] | None = None, segment: float = 1.0, threshold: float = 0.5,
    max_dt: float | None = None, align: str = "none",
) -> tuple[Any, Any, Any]:
    """A trajectory file against a timestamped truth file: ``(evaluation, estimate, truth)``
    (:func:`~.trajectory_metrics.evaluate_trajectory`, ``max_dt`` seconds, by default evo's 0.01,
    ``align`` none or se2; the
    estimate as aligned; site units are converted to metres with the site's scale, a TUM file is in
    metres already)."""
    scale = site.scale if site is not None else 1.0
    est = read_trajectory(estimates, scale=scale)
    tru = read_truth_trajectory(truth, scale=scale, fps=fps, kidnaps=kidnaps)
    ev = evaluate_trajectory(est, tru, segment=segment * scale, threshold=threshold * scale, align=align,
                             max_dt=T_MAX_DIFF if max_dt is None else max_dt)
    return ev, (ev.aligned if ev.aligned is not None else est), tru
