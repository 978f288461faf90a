"""``lwb plan-site SITE CAMERA --out OUT``: where single-frame localization will work, before labelling.

Registration is argparse only (``lwb --help`` loads no numpy); the handler imports the planning stage
(:mod:`workbench.localize.planning`). Defaults and ranges are :class:`~..planning.settings.PlanSettings`'.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from workbench.core.cli_help import defaults_help

FLAGS = (
    "grid",
    "headings",
    "margin",
    "sigma_h",
    "sigma_u",
    "sigma_h_rel",
    "sigma_u_rel",
    "min_box_px",
    "border_margin",
    "max_bound",
)


def _defaults() -> dict:
    from workbench.core.cli_help import field_defaults

    from ..planning.settings import PlanSettings

    return field_defaults(PlanSettings)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan-site",
        help="map where one frame localizes, why not, and where new landmarks would help",
        description="Predict, per free floor cell and heading, the landmarks in view, the single-frame "
        "Cramer-Rao bound and the look-alike poses, from the site map, the camera and the "
        "box-noise model; with --add, place new landmarks from a catalogue.",
        formatter_class=defaults_help(_defaults),
    )
    p.add_argument("site", help="site file or preset name (clinic, ward, lab-room)")
    p.add_argument("camera", help="camera file or preset name (robot-cam, phone-cam)")
    p.add_argument("--out", required=True, type=Path, help="folder to write (maps, CSV, HTML, JSON)")
    p.add_argument("--grid", type=float, help="floor cell size, metres ({default})")
    p.add_argument("--headings", type=int, help="headings per cell ({default})")
    p.add_argument(
        "--margin", type=float, help="cells nearer than this to walls are not planned, m ({default})"
    )
    p.add_argument("--sigma-h", type=float, help="box height noise, px ({default})")
    p.add_argument("--sigma-u", type=float, help="box centre noise, px ({default})")
    p.add_argument(
        "--sigma-h-rel", type=float, help="box height noise proportional to the height ({default})"
    )
    p.add_argument("--sigma-u-rel", type=float, help="box centre noise proportional to the width ({default})")
    p.add_argument("--min-box-px", type=float, help="smallest box side seen, px ({default})")
    p.add_argument("--border-margin", type=float, help="px from the border that count as cut ({default})")
    p.add_argument("--max-bound", type=float, help="a larger CRLB (m) counts as not localized ({default})")
    p.add_argument(
        "--negative-information",
        action="store_true",
        help="rule out look-alikes from which an unmatched landmark would be seen whole",
    )
    p.add_argument("--add", type=int, default=0, metavar="N", help="place N new landmarks (0)")
    p.add_argument(
        "--catalogue",
        type=Path,
        help="YAML list of {name, width, height, depth, z[, class]} (metres) to place from; "
        "default: a framed picture, a room sign and a poster, each a new class",
    )
    p.add_argument(
        "--poses",
        type=Path,
        help="with --add: CSV of x, y, heading_deg (site units) to place for, the poses the robot "
        "will take (default: the plan's grid)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an earlier plan-site output at --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(func=_plan_site)


def _settings(args: argparse.Namespace):
    from workbench.core.config import from_mapping

    from ..planning.settings import PlanSettings

    given = {k: getattr(args, k) for k in FLAGS if getattr(args, k) is not None}
    if args.negative_information:
        given["negative_information"] = True
    return from_mapping(PlanSettings, given)


def _plan_site(args: argparse.Namespace) -> int:
    from workbench.core.camera import check_mount_height, load_camera
    from workbench.core.errors import ConfigError
    from workbench.core.output_folders import check_output_folder, output_folder
    from workbench.core.site import load_site

    from ..planning.grid import plan_site
    from ..planning.placement import BUILT_IN, MAX_ADD, add_landmarks, check_items, load_catalogue, read_poses

    settings = _settings(args)
    if not 0 <= args.add <= MAX_ADD:
        raise ConfigError(f"--add must be an integer from 0 to {MAX_ADD}", field="add", value=args.add)
    for flag in ("catalogue", "poses"):
        if getattr(args, flag) is not None and not args.add:
            raise ConfigError(f"--{flag} goes with --add N", field=flag, show_value=False)
    site, camera = load_site(args.site), load_camera(args.camera)
    check_mount_height(camera, site)
    items = BUILT_IN if args.catalogue is None else load_catalogue(args.catalogue)
    check_items(items, site, camera, None if args.catalogue is None else str(args.catalogue))
    poses = None if args.poses is None else read_poses(args.poses, site)
    check_output_folder(args.out, overwrite=args.overwrite, command="plan-site")
    t0 = time.perf_counter()
    plans = {"site": plan_site(site, camera, settings, progress=not args.quiet)}
    picks: list[dict] = []
    planned_site = None
    if args.add:
        planned_site, picks = add_landmarks(site, camera, args.add, items, settings, poses,
                                            progress=not args.quiet)
        plans["planned site"] = plan_site(planned_site, camera, settings, progress=not args.quiet)
    placed = [p["id"] for p in picks]
    with output_folder(args.out, overwrite=args.overwrite, command="plan-site") as build:
        _write(build, plans, picks, placed, planned_site, " ".join(["lwb", *sys.argv[1:]]))
    if not args.quiet:
        _summary(plans, picks, args.out, time.perf_counter() - t0)
    return 0


def _write(build: Path, plans: dict, picks: list, placed: list, planned_site, command: str) -> None:
    from workbench.core.io_utils import atomic_write_bytes
    from workbench.core.site import save_site

    from ..planning import outputs

    pngs = {}
    for name, plan in plans.items():
        stem = "plan" if name == "site" else "plan-planned"
        outputs.write_csv(plan, build / f"{stem}.csv")
        pngs[name] = outputs.map_png(plan, name, placed if name != "site" else ())
        atomic_write_bytes(build / f"{stem}.png", pngs[name])
    if "planned site" in plans:
        pngs["before and after"] = outputs.before_after_png(plans["site"], plans["planned site"], placed)
        atomic_write_bytes(build / "before-after.png", pngs["before and after"])
    outputs.write_totals(build / "totals.json", plans, picks)
    outputs.write_html(build / "index.html", plans, pngs, picks, command)
    if planned_site is not None:
        save_site(planned_site, build / "site-planned.yaml")


def _summary(plans: dict, picks: list, out: Path, seconds: float) -> None:
    for name, plan in plans.items():
        t = plan.totals
        print(
            f"{name}: {t['poses']:,} poses; predicted single-frame localized {t['localized']:.1%}, "
            f"ambiguous {t['ambiguous']:.1%}, failed {t['failed']:.1%}; median CRLB "
            f"{t['median_bound_m'] * 100:.1f} cm"
        )
        for st in plan.stretches[:3]:
            print(
                f"  ambiguous stretch: {st['room'] or 'floor'} x {st['x0']:.2f}..{st['x1']:.2f}, "
                f"y {st['y0']:.2f}..{st['y1']:.2f} ({st['area_m2']:.2f} m2)"
            )
    for p in picks:
        print(
            f"  placed {p['id']} at ({p['x']:.2f}, {p['y']:.2f}), z {p['z']:.2f}, "
            f"facing {p['yaw_deg']:.0f} deg"
        )
    print(
        f"wrote {out}/index.html, plan.png, plan.csv, totals.json"
        + (", plan-planned.png, plan-planned.csv, before-after.png, site-planned.yaml" if picks else "")
        + f" in {seconds:.1f} s"
    )
