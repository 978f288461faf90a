"""A landmark of a site: its class, instance id, pose and size in metres (radians inside).

A leaf of the ground: :mod:`workbench.core.site_parse` builds landmarks, :mod:`workbench.core.site_checks`
checks them, :mod:`workbench.core.site` gathers them into a :class:`~workbench.core.site.Site`; all
import this module, and it imports none of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from workbench.core.appearance import Appearance


@dataclass(frozen=True)
class CenterOffsets:
    """Measured distances (metres) from a landmark's centre to a vertex, a vertical and a horizontal edge."""

    vertex: float
    vertical_edge: float
    horizontal_edge: float

    @property
    def mean(self) -> float:
        return (self.vertex + self.vertical_edge + self.horizontal_edge) / 3


@dataclass(frozen=True)
class Landmark:
    """One fixed landmark (metres, radians inside; see the module docstring).

    ``id`` names the instance, unique in its site; left empty, it is the class name.
    """

    class_name: str
    x: float
    y: float
    z: float
    width: float
    depth: float
    height: float
    yaw: float = 0.0
    mount: str = "floor"
    center_offsets: CenterOffsets | None = None
    description: str = ""
    appearance: Appearance | None = None  # photos of its faces; None: the renderer's own materials
    id: str = ""

    def __post_init__(self) -> None:
        if not self.id:
            object.__setattr__(self, "id", self.class_name)

    @property
    def position(self) -> np.ndarray:
        """The centre on the floor plane, ``(2,)``: what trilateration uses."""
        return np.array([self.x, self.y])

    @property
    def center(self) -> np.ndarray:
        """The 3D centre of the box, ``(3,)``."""
        return np.array([self.x, self.y, self.z + self.height / 2])

    def footprint(self) -> np.ndarray:
        """The four floor-plane corners, ``(4, 2)``, counter-clockwise."""
        hw, hd = self.width / 2, self.depth / 2
        local = np.array([[-hw, -hd], [hw, -hd], [hw, hd], [-hw, hd]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return local @ np.array([[c, s], [-s, c]]) + self.position

    def corners(self) -> np.ndarray:
        """The eight 3D corners, ``(8, 3)``: the bottom four, then the top four, each as in footprint()."""
        fp = self.footprint()
        bottom = np.column_stack([fp, np.full(4, self.z)])
        top = np.column_stack([fp, np.full(4, self.z + self.height)])
        return np.vstack([bottom, top])

    def reference_offset(self) -> float:
        """The centre correction q, added to a range measured to the visible face.

        The centre offset of V. M. Salas Pacheco, "Trilateration-Based Localization in Known Environments
        with Object Detection", M.S. thesis, University of South Florida, 2021.

        q is the mean of the centre-to-vertex, centre-to-vertical-edge and centre-to-horizontal-edge
        distances: the measured ones when the site file has them, otherwise computed from the size
        (vertex: half the footprint diagonal; vertical edge: half the footprint diagonal projected on
        the larger side, i.e. ``max(w, d) / 2``; horizontal edge: ``min(w, d) / 2``).
        """
        if self.center_offsets is not None:
            return self.center_offsets.mean
        w, d = self.width, self.depth
        return (math.hypot(w / 2, d / 2) + max(w, d) / 2 + min(w, d) / 2) / 3

    def contains(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Which floor points ``(N, 2)`` lie inside the footprint grown by ``margin``: ``(N,) bool``."""
        p = np.atleast_2d(points) - self.position
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local_x = p[:, 0] * c + p[:, 1] * s
        local_y = -p[:, 0] * s + p[:, 1] * c
        return (np.abs(local_x) <= self.width / 2 + margin) & (np.abs(local_y) <= self.depth / 2 + margin)
