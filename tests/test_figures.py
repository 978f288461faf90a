"""Report figures: what they draw, on hand-made tables (structure, not pixels)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from workbench.app import figures


@pytest.mark.parametrize("outliers", [0, 3])
def test_range_vs_height_keeps_its_scale_and_counts_what_it_puts_at_the_edge(outliers):
    rng = np.random.default_rng(0)
    dh = rng.normal(0, 3, 200)
    dr = 100 * (1 / (1 + dh / 100) - 1) + rng.normal(0, 0.5, 200)
    dr[:outliers] = [250.0, -180.0, 500.0][:outliers]
    fig = figures.range_vs_height(pd.DataFrame({"height_err_pct": dh, "range_err_det_pct": dr}))
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    if outliers:
        lo, hi = ax.get_ylim()
        assert hi < 100 and lo > -100  # the three long ranges do not set the scale
        assert f"{outliers} beyond ±{hi:.0f} %, drawn at the edge" in labels
        edge = ax.collections[1].get_offsets()
        assert len(edge) == outliers and np.all(np.abs(edge[:, 1]) < hi)
    else:
        assert not any("beyond" in label for label in labels)
    assert "predicted: D ∝ 1/h" in labels


def test_range_vs_height_of_an_empty_table_draws_axes_only():
    fig = figures.range_vs_height(pd.DataFrame({"height_err_pct": [], "range_err_det_pct": []}))
    assert fig.axes[0].get_xlabel() == "box height error (%)"


def test_library_figures_leave_matplotlibs_global_state_alone(tmp_path):
    """No backend switch (a notebook keeps its own) and no figure left in pyplot's registry."""
    import matplotlib
    import matplotlib.pyplot as plt

    from workbench.core.plotting import subplots
    from workbench.localize.evaluate import PoseEvaluation, plot_error_cdf

    before = matplotlib.get_backend()
    open_before = plt.get_fignums()
    fig, ax = subplots(figsize=(2, 2))
    ax.plot([0, 1], [0, 1])
    fig.savefig(tmp_path / "a.png")
    ev = PoseEvaluation(metrics=[{"solver": "ransac", "n_images": 1}], errors=[
        {"image": "a", "solver": "ransac", "status": "ok", "error": 0.1, "heading_error_deg": 1.0}])
    plot_error_cdf(ev, tmp_path / "cdf.png")
    assert (tmp_path / "a.png").stat().st_size > 0 and (tmp_path / "cdf.png").stat().st_size > 0
    assert matplotlib.get_backend() == before and plt.get_fignums() == open_before
