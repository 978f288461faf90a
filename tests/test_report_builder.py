"""The report builder: self-contained HTML, a Markdown twin whose images exist, one CSV per table."""

from __future__ import annotations

import re

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

from workbench.app.report import Report


def test_report_writes_html_md_csv_png(tmp_path):
    rep = Report("Demo <report>", tmp_path / "rep")
    rep.headline["median error"] = "4.2 cm"
    sec = rep.section("Pose")
    rep.text(sec, "Errors per solver & more.")
    frame = pd.DataFrame({"solver": ["a", "b"], "median": [0.1234, float("nan")]})
    rep.table(sec, "pose table", frame, caption="per solver")
    rep.table(sec, "pose table", frame.head(1))  # same name twice gets a distinct file
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    rep.figure(sec, "cdf", fig, caption="error CDF")
    html_path = rep.write()

    page = html_path.read_text()
    assert "Demo &lt;report&gt;" in page and "&amp; more" in page
    assert page.count("data:image/png;base64,") == 1  # embedded: opens with no server
    assert "0.123" in page and "4.2 cm" in page
    md = (tmp_path / "rep" / "report.md").read_text()
    for target in re.findall(r"\]\(([^)]+)\)", md):
        assert (tmp_path / "rep" / target).is_file(), target
    assert pd.read_csv(tmp_path / "rep" / "pose-table.csv").shape == (2, 2)
    assert pd.read_csv(tmp_path / "rep" / "pose-table-2.csv").shape == (1, 2)
    assert not list((tmp_path / "rep").glob(".*tmp"))  # nothing half-written left behind


def test_a_long_table_shows_its_first_rows_and_keeps_all_in_its_csv(tmp_path):
    rep = Report("Failures", tmp_path / "rep")
    sec = rep.section("Failures")
    rep.table(sec, "failures", pd.DataFrame({"image": [f"im{i}" for i in range(7)]}), max_rows=3)
    rep.table(sec, "short", pd.DataFrame({"image": ["a"]}), max_rows=3)
    page = rep.write().read_text()
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "im2" in page and "im3" not in page and "im3" not in md
    assert "first 3 of 7 rows; all in" in page and "first 3 of 7 rows; all in [failures.csv]" in md
    assert md.count("first 3 of") == 1
    assert pd.read_csv(tmp_path / "rep" / "failures.csv").shape == (7, 1)
