"""``lwb synth - CAMERA OUT --mode calibration-board``: board photos through a known camera, for
``lwb calibrate-camera`` and its tests (see :mod:`workbench.datasets.synth.board`).

Registration is argparse only; the renderer (numpy, OpenCV) is imported in the handler.
"""

from __future__ import annotations

import argparse

from ..synth_limits import MAX_FLOOR, SUPERSAMPLE


def add_board_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``--mode calibration-board`` (``--images`` counts the views there, 0 to
    :data:`~.synth_limits.MAX_VIEWS`, 20 by default)."""
    g = p.add_argument_group("calibration-board mode")
    g.add_argument(
        "--board-pattern",
        choices=("chessboard", "charuco"),
        default="chessboard",
        help="the board rendered (default: chessboard)",
    )
    g.add_argument(
        "--board-inner", default="9x6", help="inner corners across x down, 2 to 60 each (default: 9x6)"
    )
    g.add_argument(
        "--board-square", default="25mm", help="side of a square with its unit, up to 2 m (default: 25mm)"
    )
    g.add_argument(
        "--floor-images",
        type=int,
        default=1,
        help=f"photos of the board on the floor from the camera as mounted, 0 to {MAX_FLOOR} (default: 1)",
    )
    g.add_argument(
        "--supersample",
        type=int,
        default=4,
        help=f"sub-pixels per pixel along each axis, for anti-aliased edges, {SUPERSAMPLE[0]} to "
        f"{SUPERSAMPLE[1]} (default: 4)",
    )


def run_board(args: argparse.Namespace) -> int:
    from workbench.core.board import Board, parse_inner, parse_length
    from workbench.core.camera import load_camera

    from ..synth.board import BoardSetSettings, render_board_set

    # parsed here, not by board_from_text, so that an error names synth's own options
    cols, rows = parse_inner(args.board_inner, field="--board-inner")
    board = Board(args.board_pattern, cols, rows, parse_length(args.board_square, field="--board-square"))
    camera = load_camera(args.camera)
    n_views = 20 if args.images is None else args.images
    settings = BoardSetSettings(
        board=board,
        n_views=n_views,
        n_floor=args.floor_images,
        seed=args.seed,
        supersample=args.supersample,
        overwrite=args.overwrite,
        progress=not args.no_progress,
    )
    result = render_board_set(camera, args.out, settings)
    print(
        f"rendered {n_views} views and {args.floor_images} floor photo(s) of a {board.cols}x{board.rows} "
        f"{board.pattern} ({board.square * 1000:g} mm squares) through camera {camera.name!r} to "
        f"{result['out']}"
    )
    print(f"  views: {result['views']}; floor: {result['floor']}; true camera: {result['truth']}")
    pattern = " --pattern charuco" if board.pattern == "charuco" else ""
    floor = f" --floor {result['floor']}" if args.floor_images else ""
    print(
        f"  lwb calibrate-camera {result['views']}{pattern} --inner {board.cols}x{board.rows} --square "
        f"{board.square * 1000:g}mm{floor} --out camera.yaml"
    )
    return 0
