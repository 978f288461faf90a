"""Calibration boards: a printed chessboard or ChArUco board and its corners in the board's own frame.

The board frame is OpenCV's: the origin at the outer top-left corner of the top-left square, ``x``
along a row of squares, ``y`` down the columns, ``z = 0`` on the printed surface, lengths in metres.
Inner corner ``(i, j)`` (``i`` across, ``j`` down) lies at ``((i + 1) s, (j + 1) s, 0)``, listed row
by row: the order of ``cv2.aruco.CharucoBoard.getChessboardCorners`` and of a chessboard found
upright. A board of ``cols x rows`` inner corners has ``(cols + 1) x (rows + 1)`` squares; the top-left
square is black, as in OpenCV's ChArUco boards.

Shared by the renderer (``lwb synth --mode calibration-board``) and ``lwb calibrate-camera``, so that
both read ``--inner 9x6 --square 25mm`` the same way.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.core.config import require, require_choice
from workbench.core.errors import InputError
from workbench.core.units import METRES_PER_UNIT

PATTERNS = ("chessboard", "charuco")
MAX_INNER = 60  # inner corners per side: more than any printable board, and it bounds the work
_INNER = re.compile(r"^\s*(\d{1,4})\s*[xX×]\s*(\d{1,4})\s*$")
_LENGTH = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([a-z]+)\s*$")


@dataclass(frozen=True)
class Board:
    """A calibration board.

    Parameters
    ----------
    pattern : str
        ``"chessboard"`` or ``"charuco"`` (a chessboard with ArUco markers in its white squares, which
        is found even when partly hidden or cut by the image border).
    cols, rows : int
        Inner corners across and down (a 9x6 board has 10 x 7 squares).
    square : float
        Side of one square, metres.
    marker : float
        ChArUco only: the marker's side as a fraction of the square.
    dictionary : str
        ChArUco only: the marker dictionary, a ``cv2.aruco`` name such as ``DICT_5X5_100``.
    """

    pattern: str = "chessboard"
    cols: int = 9
    rows: int = 6
    square: float = 0.025
    marker: float = 0.7
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        require_choice(self.pattern, "pattern", PATTERNS)
        for name in ("cols", "rows"):
            v = getattr(self, name)
            require(isinstance(v, int) and 2 <= v <= MAX_INNER, name, f"be an integer in [2, {MAX_INNER}]", v)
        require(
            math.isfinite(self.square) and 0 < self.square <= 2.0,
            "square",
            "lie in (0, 2] metres",
            self.square,
        )
        require(
            math.isfinite(self.marker) and 0.2 <= self.marker <= 0.95,
            "marker",
            "lie in [0.2, 0.95]",
            self.marker,
        )

    @property
    def squares(self) -> tuple[int, int]:
        """Squares across and down."""
        return self.cols + 1, self.rows + 1

    @property
    def size(self) -> tuple[float, float]:
        """Width and height of the squared area, metres."""
        return (self.cols + 1) * self.square, (self.rows + 1) * self.square

    def corners(self) -> np.ndarray:
        """Every inner corner ``(cols * rows, 3)`` in the board frame, row by row."""
        i, j = np.meshgrid(np.arange(1, self.cols + 1), np.arange(1, self.rows + 1))
        return np.column_stack([i.ravel(), j.ravel(), np.zeros(i.size)]) * self.square

    def charuco(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` of this board (ChArUco pattern only)."""
        import cv2

        if self.pattern != "charuco":
            raise ValueError(f"a {self.pattern} board has no ArUco markers")
        name = self.dictionary
        if not name.startswith("DICT_") or not isinstance(getattr(cv2.aruco, name, None), int):
            raise InputError(
                "is not a cv2.aruco dictionary (e.g. DICT_4X4_50, DICT_5X5_100, DICT_6X6_250)",
                field="dictionary",
                value=name,
            )
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        n_markers = (self.squares[0] * self.squares[1]) // 2
        if n_markers > dictionary.bytesList.shape[0]:
            raise InputError(
                f"holds {dictionary.bytesList.shape[0]} markers; a board of "
                f"{self.squares[0]} x {self.squares[1]} squares needs {n_markers}",
                field="dictionary",
                value=name,
            )
        return cv2.aruco.CharucoBoard(self.squares, self.square, self.square * self.marker, dictionary)

    def texture(self, px_per_square: int = 64, margin: int = 1) -> np.ndarray:
        """The printed board as a grey ``uint8`` image, ``margin`` white squares around the pattern.

        Texture pixel ``(a, b)`` covers board coordinates ``[(a - m) / p, (a + 1 - m) / p) * square``
        with ``p = px_per_square`` and ``m = margin * p``.
        """
        p, (nx, ny) = int(px_per_square), self.squares
        m = margin * p
        if self.pattern == "charuco":
            size = (nx * p + 2 * m, ny * p + 2 * m)
            return self.charuco().generateImage(size, marginSize=m, borderBits=1)
        cells = (np.add.outer(np.arange(ny), np.arange(nx)) % 2).astype(np.uint8) * 255  # (0, 0) black
        out = np.full((ny * p + 2 * m, nx * p + 2 * m), 255, np.uint8)
        out[m : m + ny * p, m : m + nx * p] = np.kron(cells, np.ones((p, p), np.uint8))
        return out


def parse_inner(text: str, *, field: str = "--inner") -> tuple[int, int]:
    """``"9x6"`` -> ``(9, 6)``: inner corners across and down."""
    match = _INNER.match(str(text))
    if match is None:
        raise InputError(
            "must be COLSxROWS inner corners, e.g. 9x6 (a board of 10 x 7 squares)", field=field, value=text
        )
    cols, rows = int(match[1]), int(match[2])
    if not (2 <= cols <= MAX_INNER and 2 <= rows <= MAX_INNER):
        raise InputError(
            f"must count 2 to {MAX_INNER} inner corners each way (corners where four squares "
            "meet, not squares)",
            field=field,
            value=text,
        )
    return cols, rows


def parse_length(text: str, *, field: str = "--square", largest: float = 2.0, zero: bool = False) -> float:
    """``"25mm"``, ``"2.5 cm"``, ``"1in"`` -> metres; a bare number is refused (which unit?), but ``"0"``
    is zero where ``zero`` allows it."""
    if zero and str(text).strip() == "0":
        return 0.0
    match = _LENGTH.match(str(text).lower())
    units = ", ".join(METRES_PER_UNIT)
    if match is None or match[2] not in METRES_PER_UNIT:
        raise InputError(f"must be a length with its unit ({units}), e.g. 25mm", field=field, value=text)
    metres = float(match[1]) * METRES_PER_UNIT[match[2]]
    if not (math.isfinite(metres) and (metres >= 0 if zero else metres > 0) and metres <= largest):
        lowest = "a length from 0" if zero else "a positive length"
        raise InputError(f"must be {lowest} up to {largest:g} m", field=field, value=text)
    return metres


def board_from_text(pattern: str, inner: str, square: str, **kwargs: Any) -> Board:
    """The board of ``--pattern``, ``--inner`` and ``--square`` as the user typed them."""
    require_choice(pattern, "--pattern", PATTERNS)
    cols, rows = parse_inner(inner)
    return Board(pattern, cols, rows, parse_length(square), **kwargs)
