"""``lwb localize --associate``: the :class:`~.associator.Associator` per image, and what it writes.

On a site whose classes repeat (a clinic's exit signs, beds) a box's class does not name its landmark:
each image's boxes are assigned to instances and the pose fitted with them. The poses CSV keeps every
column of :data:`~.io.POSE_COLUMNS` (solver ``associate``; status ``ok``, ``ambiguous`` or ``failed``)
and adds :data:`EXTRA_COLUMNS`:

``assignment``
    ``j=id`` per detection ``j`` (its index in the image's detections), ``;``-separated; ``j=`` where the
    box was left unassigned (clutter, gated, a class the site lacks).
``likelihood_ratio``
    How many times likelier the best hypothesis is than the runner-up (empty without one); the status is
    ``ambiguous`` where it is below ``ambiguity_ratio`` (100) and the two poses lie apart.
``alternatives``
    The ranked hypotheses, best first, ``;``-separated, each ``x y heading_deg ratio`` (site units,
    ``ratio`` as above, 1 for the best).
``n_hypotheses``
    Poses that survived the floor, wall and prior pruning.

``--json`` writes the same per image with each alternative's own assignment. Lengths are in the site's
units, like every file the command reads and writes. Nothing here imports torch.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.camera import Camera
from workbench.core.config import suggest
from workbench.core.errors import ConfigError
from workbench.core.io_utils import atomic_write_json, json_safe
from workbench.core.site import Site

from ..association.associator import AssociationSettings, Associator
from ..batch import crlb_bound
from ..io import POSE_COLUMNS, RANGE_COLUMNS, ImageDetections, PoseRecord, ranged_rows, write_csv
from ..ranging.types import RangingSettings
from ..solvers.uncertainty import gdop

SOLVER = "associate"
EXTRA_COLUMNS = ("assignment", "likelihood_ratio", "alternatives", "n_hypotheses")
COLUMNS = (*POSE_COLUMNS, *EXTRA_COLUMNS)
RANGES_COLUMNS = (*RANGE_COLUMNS, "instance")
#: The :class:`Associator` parameters ``--param`` may set.
PARAMS = ("gate_sigma", "ambiguity_ratio", "ambiguity_distance", "max_hypotheses", "loss", "f_scale")
#: Degrees: the heading's sigma of a ``--prior`` that gives a heading but not its sigma.
PRIOR_SIGMA_HEADING_DEG = 15.0
_PRIOR_FORM = "--prior must be x,y,heading,sigma[,sigma_heading] (site units; degrees; heading '-': unknown)"


def _prior_number(text: str, what: str, raw: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ConfigError(
            f"{_PRIOR_FORM}: its {what} {text.strip()!r} is not a finite number",
            field="prior",
            value=raw,
            show_field=False,
        )
    return value


def parse_prior(text: str, scale: float = 1.0) -> tuple[float, float, float | None, float, float | None]:
    """``--prior x,y,heading,sigma[,sigma_heading]`` -> the :class:`Associator`'s ``prior``.

    ``x``, ``y`` and ``sigma`` are in the site's units (``scale`` metres each), ``heading`` and
    ``sigma_heading`` in degrees (``heading`` ``-``: unknown, position only; ``sigma_heading`` defaults
    to :data:`PRIOR_SIGMA_HEADING_DEG`). Returns metres and radians; a bad value is a one-line
    :class:`ConfigError` naming ``--prior`` and the value.
    """
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) not in (4, 5):
        raise ConfigError(
            f"{_PRIOR_FORM}: 4 or 5 comma-separated values, not {len(parts)}",
            field="prior",
            value=text,
            show_field=False,
        )
    x, y = (_prior_number(p, n, text) for p, n in zip(parts[:2], ("x", "y")))
    heading = None if parts[2] in ("-", "") else _prior_number(parts[2], "heading", text)
    sigma = _prior_number(parts[3], "sigma", text)
    sigma_h = _prior_number(parts[4], "sigma_heading", text) if len(parts) == 5 else PRIOR_SIGMA_HEADING_DEG
    for value, what in ((sigma, "sigma"), (sigma_h, "sigma_heading")):
        if not value > 0:
            raise ConfigError(
                f"{_PRIOR_FORM}: its {what} must be positive", field="prior", value=text, show_field=False
            )
    return (
        x * scale,
        y * scale,
        None if heading is None else math.radians(heading),
        sigma * scale,
        None if heading is None else math.radians(sigma_h),
    )


def associator_params(params: Mapping[str, Any]) -> dict[str, Any]:
    """``--param`` values for the :class:`Associator`, refusing names it lacks with the nearest."""
    for key in params:
        if key not in PARAMS:
            raise ConfigError(
                f"--associate has no parameter {key!r}.{suggest(key, PARAMS)} "
                f"Parameters: {', '.join(PARAMS)}",
                field="param",
                show_value=False,
            )
    return dict(params)


def make_associator(
    site: Site,
    camera: Camera,
    settings: RangingSettings | None,
    prior: Sequence[float | None] | None,
    params: Mapping[str, Any],
) -> Associator:
    """An :class:`Associator` whose bad parameters are a one-line error now, not at the first image."""
    given = associator_params(params)
    try:
        est_settings = AssociationSettings(**given)
        est = Associator(site, camera, settings=est_settings, prior=prior, ranging=settings)
        est._validate_params()
    except ValueError as exc:  # ConfigError included: say which command's parameters they are
        raise ConfigError(f"--associate: {exc}", field="param", show_value=False) from None
    return est


def associate_frames(
    frames: Iterable[ImageDetections], est: Associator, site: Site, *, progress: bool = False
) -> tuple[list[PoseRecord], list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """Associate and fit every frame: ``(pose records, poses CSV rows, ranges CSV rows, JSON entries)``,
    in site units."""
    from tqdm import tqdm

    records, rows, table, entries = [], [], [], []
    for frame in tqdm(list(frames), desc="associate", unit="img", disable=not progress):
        est.fit(frame.detections, image_size=frame.size)
        record = pose_record(frame.image, est)
        records.append(record)
        rows.append({**record.to_row(site), **extra_fields(est, site)})
        assigned = est.assignment_
        table.extend(
            {**row, "instance": assigned[r.index] or ""}
            for r, row in zip(est.ranged_, ranged_rows(frame.image, est.ranged_, site))
        )
        entries.append(json_entry(frame, est, site))
    return records, rows, table, entries


def pose_record(image: str, est: Associator) -> PoseRecord:
    """The poses CSV's record of one fitted image (the heading too where the frame is ambiguous)."""
    found = est.status_ != "failed"
    pos = np.asarray(est.position_, dtype=float)
    obs = est.observations_
    return PoseRecord(
        image=image,
        solver=SOLVER,
        x=float(pos[0]),
        y=float(pos[1]),
        heading=est.heading_ if found else None,
        status=est.status_,
        message=est.message_,
        n_detections=len(est.assignment_),
        n_used=sum(a is not None for a in est.assignment_),
        n_gated=sum(not r.ok for r in est.ranged_),
        covariance=np.asarray(est.covariance_, dtype=float)[:2, :2],
        crlb_bound=crlb_bound(obs, pos, est.heading_) if found else math.nan,
        flags=tuple(est.flags_),
        gdop=gdop(pos, np.array([o.position for o in obs])) if found and len(obs) >= 2 else math.nan,
    )


def _ratio(llr: float) -> float:
    """Best over this hypothesis' likelihood, from its log-likelihood ratio ``llr <= 0``."""
    return math.exp(min(-llr, 700.0))


def extra_fields(est: Associator, site: Site) -> dict[str, str]:
    """The :data:`EXTRA_COLUMNS` of one fitted image."""
    s = site.scale
    alts = est.alternatives_
    return {
        "assignment": ";".join(f"{j}={i or ''}" for j, i in enumerate(est.assignment_)),
        "likelihood_ratio": f"{_ratio(alts[1][2]):.6g}" if len(alts) > 1 else "",
        "alternatives": ";".join(
            f"{x / s:.6g} {y / s:.6g} {math.degrees(h):.6g} {_ratio(llr):.6g}" for (x, y, h), _, llr in alts
        ),
        "n_hypotheses": str(est.n_hypotheses_),
    }


def json_entry(frame: ImageDetections, est: Associator, site: Site) -> dict[str, Any]:
    """One image of ``--json``: pose, status, the assignment per detection and the ranked alternatives."""
    s = site.scale
    found = est.status_ != "failed"
    dets = list(frame.detections)
    return {
        "image": frame.image,
        "status": est.status_,
        "message": est.message_,
        "x": float(est.position_[0]) / s if found else None,
        "y": float(est.position_[1]) / s if found else None,
        "heading_deg": math.degrees(est.heading_) if found and est.heading_ is not None else None,
        "assignment": [
            {"detection": j, "class_name": dets[j].class_name, "landmark": i}
            for j, i in enumerate(est.assignment_)
        ],
        "alternatives": [
            {
                "rank": k,
                "x": x / s,
                "y": y / s,
                "heading_deg": math.degrees(h),
                "log_likelihood_ratio": llr,
                "likelihood_ratio": _ratio(llr),
                "assignment": list(ids),
            }
            for k, ((x, y, h), ids, llr) in enumerate(est.alternatives_)
        ],
        "n_hypotheses": est.n_hypotheses_,
        "flags": list(est.flags_),
    }


def run_associate(
    frames: Sequence[ImageDetections],
    est: Associator,
    site: Site,
    *,
    out: Path,
    ranges_out: Path | None = None,
    json_out: Path | None = None,
    progress: bool = False,
) -> tuple[list[PoseRecord], list[str]]:
    """Associate every frame and write the poses CSV (and the ranges CSV, the JSON): ``(records, notes)``,
    the notes saying what was written, for the console."""
    records, rows, table, entries = associate_frames(frames, est, site, progress=progress)
    write_csv(out, rows, COLUMNS)
    notes = [f"wrote {out} ({len(rows)} rows, lengths in {site.units})"]
    if ranges_out is not None:
        write_csv(ranges_out, table, RANGES_COLUMNS)
        gated = sum(bool(r["gated"]) for r in table)
        notes.append(f"wrote {ranges_out} ({len(table)} boxes, {gated} gated; ranges to the nearest face)")
    if json_out is not None:
        atomic_write_json(json_out, json_safe({"units": site.units, "site": site.name, "images": entries}))
        notes.append(f"wrote {json_out} ({len(entries)} images: assignments and ranked alternatives)")
    return records, notes
