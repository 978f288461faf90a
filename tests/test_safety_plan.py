"""Safety suite, lwb plan-site: hostile sites, catalogues, settings and outputs.

Each case runs under the ``guarded`` harness (exit code, one error line naming the file, field and
value, inputs unchanged, nothing written outside OUT).
"""

from __future__ import annotations

import pytest

from workbench.core.site import load_site, save_site

QUICK = ("--grid", "1.0", "--headings", "2", "--quiet")


@pytest.fixture
def site(tmp_path):
    path = tmp_path / "lab.yaml"
    save_site(load_site("lab-room"), path)
    return path


def plan(site, out, *extra) -> list:
    return ["plan-site", site, "robot-cam", "--out", out, *QUICK, *extra]


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        ("- {name: p, width: 0.5, height: 0.5, depth: 0.01}", ("cat.yaml", "items[0].z")),
        (
            "- {name: p, width: 1, height: 0.5, depth: 0.01, z: 1, class: nope}",
            ("cat.yaml", "items[0].class", "nope"),
        ),
        ("- {name: p, width: 1, height: 0.5, depth: 0.01, z: 2.9}", ("cat.yaml", "items[0].z")),
        ("{items: 3}", ("cat.yaml", "items")),
        ("- [1, 2]", ("cat.yaml", "items[0]")),
        ("a: [", ("cat.yaml",)),
    ],
)
def test_a_bad_catalogue_is_one_line_naming_file_and_field(tmp_path, site, guarded, text, needles):
    cat = tmp_path / "cat.yaml"
    cat.write_text(text)
    out = tmp_path / "out"
    guarded(
        plan(site, out, "--add", "1", "--catalogue", cat), inputs=[site, cat], outputs=[out]
    ).expect_error(2, *needles)
    assert not out.exists()


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (("--grid", "0"), ("grid", "0")),
        (("--grid", "nan"), ("grid", "nan")),
        (("--headings", "0"), ("headings", "0")),
        (("--sigma-h-rel", "-1"), ("sigma_h_rel", "-1")),
        (("--add", "-1"), ("add", "-1")),
        (("--add", "1000"), ("add", "1000")),
        (("--grid", "0.001"), ("grid", "0.001")),
    ],
)
def test_bad_settings_are_one_line(tmp_path, site, guarded, extra, needles):
    out = tmp_path / "out"
    guarded(plan(site, out, *extra), inputs=[site], outputs=[out]).expect_error(2, *needles)
    assert not out.exists()


def test_a_catalogue_without_add_is_refused(tmp_path, site, guarded):
    cat = tmp_path / "cat.yaml"
    cat.write_text("- {name: p, width: 0.5, height: 0.5, depth: 0.01, z: 1}")
    out = tmp_path / "out"
    guarded(plan(site, out, "--catalogue", cat), inputs=[site, cat], outputs=[out]).expect_error(2, "--add")


def test_a_missing_site_is_one_line_naming_it(tmp_path, guarded):
    out = tmp_path / "out"
    guarded(plan(tmp_path / "nowhere.yaml", out), inputs=[], outputs=[out]).expect_error(2, "nowhere.yaml")


def test_a_broken_site_names_its_field(tmp_path, guarded):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: x\nunits: m\nfloor: {width: 4, depth: 3}\nlandmarks:\n  - {class: a, x: 1, y: 1, z: 0, "
        "width: -1, depth: 0.2, height: 0.5}\n"
    )
    out = tmp_path / "out"
    guarded(plan(bad, out), inputs=[bad], outputs=[out]).expect_error(2, "bad.yaml", "width")


def test_out_inside_an_input_or_a_foreign_folder_is_refused(tmp_path, site, guarded):
    guarded(plan(site, site), inputs=[site], outputs=[]).expect_error(2, "lab.yaml")
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    guarded(plan(site, foreign), inputs=[site, foreign], outputs=[]).expect_error(2, "mine")


def test_a_rerun_needs_overwrite_and_replaces_only_its_own_output(tmp_path, site, guarded):
    out = tmp_path / "out"
    r = guarded(plan(site, out), inputs=[site], outputs=[out])
    assert r.code == 0, r.err
    guarded(plan(site, out), inputs=[site], outputs=[out]).expect_error(2, "out")
    assert guarded(plan(site, out, "--overwrite"), inputs=[site], outputs=[out]).code == 0


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        ("x,y\n1,1\n", ("poses.csv", "heading_deg")),
        ("x,y,heading_deg\n1,nan,0\n", ("poses.csv", "row 2: y", "nan")),
        ("x,y,heading_deg\n99999,1,0\n", ("poses.csv", "row 2: x, y", "99999")),
        ("x,y,heading_deg\n", ("poses.csv", "rows")),
    ],
)
def test_bad_scoring_poses_are_one_line(tmp_path, site, guarded, text, needles):
    poses = tmp_path / "poses.csv"
    poses.write_text(text)
    out = tmp_path / "out"
    guarded(
        plan(site, out, "--add", "1", "--poses", poses), inputs=[site, poses], outputs=[out]
    ).expect_error(2, *needles)
