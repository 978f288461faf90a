"""The report of ``lwb calibrate-camera``: a PNG of four panels and the console summary.

Panels: the RMS reprojection error per view (high-error and dropped views marked), the corners'
coverage of the image as a heat map (empty borders are where the distortion is extrapolated), the
distortion's displacement over the image, and the parameters with their standard deviations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workbench.core.io_utils import atomic_open
from workbench.core.plotting import subplots

from .calibration import CameraCalibration, MountEstimate, coverage


def distortion_shift(
    camera_matrix: np.ndarray, dist_coeffs: np.ndarray, image_size: tuple[int, int], step: int = 16
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel grid ``u, v`` and how far (px) the distortion moves each pixel's ray from its pinhole image."""
    import cv2

    w, h = image_size
    u, v = np.meshgrid(np.arange(0, w, step, dtype=float), np.arange(0, h, step, dtype=float))
    uv = np.column_stack([u.ravel(), v.ravel()]).reshape(-1, 1, 2)
    ideal = cv2.undistortPoints(
        uv, camera_matrix, dist_coeffs, P=camera_matrix, criteria=(3, 60, 1e-12)
    ).reshape(-1, 2)
    return u, v, np.linalg.norm(ideal - uv.reshape(-1, 2), axis=1).reshape(u.shape)


def parameter_lines(cal: CameraCalibration) -> list[str]:
    """``fx = 524.92 ± 0.15 px`` ...: the estimates and OpenCV's standard deviations."""
    lines = []
    for name, value in cal.intrinsics().items():
        unit = " px" if name in ("fx", "fy", "cx", "cy") else ""
        digits = ".2f" if unit else ".5f"
        lines.append(f"{name} = {value:{digits}} ± {cal.std_[name]:{digits}}{unit}")
    lines.append(cal.k3_note_)
    return lines


def mount_lines(
    mounts: Sequence[MountEstimate], mean: MountEstimate | None, units: str, scale: float
) -> list[str]:
    if mean is None:
        return ["mount: no --floor photo; mount_height and pitch come from --base or are placeholders"]
    heights = np.array([m.height for m in mounts]) / scale
    spread = f" (spread {heights.std():.3g} {units})" if len(mounts) > 1 else ""
    return [
        f"mount from {len(mounts)} floor photo(s): height {mean.height / scale:.4g} {units}{spread}, pitch "
        f"{math.degrees(mean.pitch):.2f} deg, roll {math.degrees(mean.roll):.2f} deg (roll is not in the "
        "camera file)"
    ]


def plot_report(
    cal: CameraCalibration,
    path: str | Path,
    *,
    mounts: Sequence[MountEstimate] = (),
    mean: MountEstimate | None = None,
    units: str = "m",
    scale: float = 1.0,
    skipped: int = 0,
) -> Path:
    """Write the four-panel PNG report of a fitted :class:`CameraCalibration` to ``path``."""
    fig, axes = subplots(2, 2, figsize=(11, 8), dpi=100)
    _errors_panel(axes[0, 0], cal)
    _coverage_panel(fig, axes[0, 1], cal)
    _distortion_panel(fig, axes[1, 0], cal)
    ax = axes[1, 1]
    ax.axis("off")
    text = [
        f"{len(cal.views_)} views, {skipped} photo(s) without the board",
        f"RMS {cal.rms_:.3f} px",
        *parameter_lines(cal),
        *mount_lines(mounts, mean, units, scale),
        *(f"warning: {w}" for w in cal.warnings_),
    ]
    block = "\n".join(_wrap(line, 70) for line in text)
    rows = block.count("\n") + 1
    ax.text(
        0,
        1,
        block,
        va="top",
        ha="left",
        family="monospace",
        fontsize=7.5 if rows <= 36 else max(4.0, 7.5 * 36 / rows),  # many warnings: smaller, all shown
        transform=ax.transAxes,
    )
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png")
    return Path(path)


def _wrap(line: str, width: int) -> str:
    import textwrap

    return "\n  ".join(textwrap.wrap(line, width)) or line


def _errors_panel(ax: object, cal: CameraCalibration) -> None:
    names = [v.name for v in cal.views_] + list(cal.dropped_)
    errors = list(cal.view_rms_) + [math.nan] * len(cal.dropped_)
    colours = ["tab:red" if n in cal.high_error_ else "tab:blue" for n in names[: len(cal.views_)]]
    x = np.arange(len(names))
    ax.bar(x[: len(cal.views_)], errors[: len(cal.views_)], color=colours)
    for i in x[len(cal.views_) :]:
        ax.text(i, 0, "dropped", rotation=90, fontsize=6, ha="center", va="bottom", color="grey")
    ax.axhline(
        cal.settings.max_error,
        color="tab:red",
        ls="--",
        lw=1,
        label=f"--max-error {cal.settings.max_error:g}",
    )
    ax.axhline(cal.rms_, color="k", lw=1, label=f"overall {cal.rms_:.3f} px")
    ax.set_xticks(x, [n if len(n) <= 14 else n[:6] + "…" + n[-6:] for n in names], rotation=90, fontsize=6)
    ax.set_ylabel("RMS reprojection error (px)")
    ax.set_title("error per view", fontsize=10)
    ax.legend(fontsize=7)


def _coverage_panel(fig: object, ax: object, cal: CameraCalibration) -> None:
    w, h = cal.image_size_
    cells = (max(4, round(w / 20)), max(3, round(h / 20)))
    counts, _ = coverage(cal.views_, cal.image_size_, cells)
    im = ax.imshow(counts, extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="magma", interpolation="nearest")
    uv = np.vstack([v.image_points for v in cal.views_])
    ax.plot(uv[:, 0], uv[:, 1], ".", ms=1, color="cyan", alpha=0.4)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_title(
        f"corner coverage: {cal.coverage_:.0%} of an {cal.settings.coverage_grid[0]}x"
        f"{cal.settings.coverage_grid[1]} grid",
        fontsize=10,
    )
    fig.colorbar(im, ax=ax, label="corners per cell", shrink=0.8)


def _distortion_panel(fig: object, ax: object, cal: CameraCalibration) -> None:
    w, h = cal.image_size_
    u, v, shift = distortion_shift(
        cal.camera_matrix_, cal.dist_coeffs_, cal.image_size_, step=max(4, w // 64)
    )
    im = ax.contourf(u, v, shift, levels=12, cmap="viridis")
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_title(f"distortion: shift from the pinhole image (max {np.nanmax(shift):.1f} px)", fontsize=10)
    fig.colorbar(im, ax=ax, label="px", shrink=0.8)
