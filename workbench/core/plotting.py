"""Figures without matplotlib's global state.

``pyplot`` keeps a registry of open figures and a process-wide backend: calling
``matplotlib.use("Agg")`` inside a library function switches a notebook user's backend, and a figure
never closed stays in the registry. A :class:`matplotlib.figure.Figure` made directly belongs to no
registry and renders with Agg when saved, whatever the backend: nothing to switch, nothing to close.
"""

from __future__ import annotations

from typing import Any


def subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float] | None = None,
             dpi: float | None = None, **kwargs: Any) -> tuple[Any, Any]:
    """``(fig, axes)`` as ``pyplot.subplots`` returns them, on a figure no registry holds."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    return fig, fig.subplots(nrows, ncols, **kwargs)
