"""One landmark's material look (:class:`Look`), drawn by :func:`.materials.make_look` and read by the
face painters of :mod:`.materials`, :mod:`.decor` and :mod:`.upholstery`: a leaf they all import."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Look:
    """One object's material, layout and colours, shared by its six faces.

    Parameters
    ----------
    material, kind
        The family (:data:`MATERIALS`) and the layout (``fridge``, ``shelf``, ``bed``, ... or
        ``generic``).
    base, accent, trim
        RGB colours: the body, a second colour (a freezer door, a blanket, a cushion), metal parts.
    size
        ``(width, depth, height)`` in metres.
    tall
        Whether the object stands on a narrow base (a monitor on a cart).
    """

    material: str
    kind: str
    base: np.ndarray
    accent: np.ndarray
    trim: np.ndarray
    size: tuple[float, float, float]
    tall: bool = False
