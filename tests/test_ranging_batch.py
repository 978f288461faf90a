"""The batched projective fit: ProjectiveFit's answers, every box of a frame solved at once."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from workbench.core.boxes import Box
from workbench.core.camera import Camera, Pose, load_camera
from workbench.core.detection import DetectedBox
from workbench.core.site import load_site, site_from_mapping
from workbench.localize.ranging.boxes import RangingSettings, range_boxes
from workbench.localize.ranging.gates import border_cuts, fittable
from workbench.localize.ranging.pinhole import off_axis_factor, off_axis_factors
from workbench.localize.ranging.projective import ProjectiveFit, ProjectiveSettings, project_box
from workbench.localize.ranging.projective_batch import ProjectiveBatch, far_crossing


def _camera(**over) -> Camera:
    kw = dict(name="c", width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5, mount_height=1.2,
              distortion=(-0.02, 0.005, 0.0, 0.0, 0.0))
    kw.update(over)
    return Camera(**kw)


_SITE = site_from_mapping({"floor": {"width": 10, "depth": 10, "wall_height": 3.5}, "landmarks": [
    {"class": "post", "x": 5, "y": 5, "width": 0.6, "depth": 0.4, "height": 2.0, "yaw": 25},
    {"class": "chair", "x": 6, "y": 4, "width": 0.9, "depth": 0.8, "height": 0.9, "yaw": 70},
    {"class": "sign", "x": 4, "y": 6, "z": 1.9, "width": 0.4, "depth": 0.05, "height": 0.3, "yaw": 180,
     "mount": "wall"},
]})


@pytest.mark.parametrize(("miss", "cell"), [
    ([np.nan, np.nan, 1.0, 0.5, -0.2, -1.0], 4),  # out of view far away, then one crossing
    ([1.0, 2.0, 3.0, 4.0], -1),  # no crossing
    ([1.0, np.nan, -1.0, -2.0], -1),  # in view, then not: the projection broke down first
    ([np.nan, 1.0, -1.0, 1.0], 2),  # the first crossing met coming in from far
])
def test_far_crossing_picks_what_the_scalar_scan_picks(miss, cell):
    grid = np.geomspace(20.0, 0.5, len(miss))[None]
    assert far_crossing(grid, np.array([miss]))[0] == cell


@pytest.mark.parametrize("camera", [_camera(), _camera(pitch=-0.15), load_camera("phone-cam")])
@pytest.mark.parametrize("dimension", ["height", "width"])
def test_off_axis_factors_are_the_factor_of_each_box(camera, dimension):
    boxes = [Box(10, 20, 60, 200), Box(300, 200, 340, 280), Box(590, 5, 639, 470), Box(100, 50, 100, 50)]
    got = off_axis_factors(camera, np.array([b.to_array() for b in boxes]), dimension)
    want = [off_axis_factor(camera, b, dimension) for b in boxes]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert math.isnan(got[-1])  # a box of no size spans no angle


def _frame(pose: Pose, camera: Camera, rng: np.random.Generator, jitter: float):
    """The landmarks seen from ``pose``: (landmark, box, cut) with the box jittered and clipped."""
    out = []
    for lm in _SITE.landmarks:
        box = project_box(lm, camera, pose)
        if box is None or box.height < 6:
            continue
        e = rng.normal(0.0, jitter, 4)
        box = Box(max(box.x1 + e[0], 0.0), max(box.y1 + e[1], 0.0), min(box.x2 + e[2], camera.width),
                  min(box.y2 + e[3], camera.height))
        cut, _ = border_cuts(box, camera.width, camera.height, 1.0)
        if box.height > 4 and fittable(cut, "height"):
            out.append((lm, box, cut))
    return out


@settings(max_examples=40, deadline=None, derandomize=True)
@given(x=st.floats(1.0, 9.0), y=st.floats(1.0, 9.0), turn=st.floats(-0.6, 0.6), pitch=st.floats(-0.12, 0.12),
       jitter=st.sampled_from([0.0, 2.0]), seed=st.integers(0, 2**16))
def test_property_batch_fit_is_the_scalar_fit(x, y, turn, pitch, jitter, seed):
    """Seeded property: every box of a frame, whole or cut, gets ProjectiveFit's range, bearing and
    slope; where ProjectiveFit finds none, the batch finds none either, or one that fits the box."""
    rng = np.random.default_rng(seed)
    cam = _camera(pitch=pitch)
    pose = Pose(x, y, math.atan2(5 - y, 5 - x) + turn)
    seen = _frame(pose, cam, rng, jitter)
    assume(seen and all(np.hypot(*(lm.position - pose.position)) > 0.8 for lm, _, _ in seen))
    lms, boxes, cuts = zip(*seen)
    bearings = cam.bearing(np.array([b.center for b in boxes]))
    toward = np.array([pose.position - lm.position for lm in lms]) + rng.normal(0, 0.05, (len(lms), 2))
    batch = ProjectiveBatch(cam, max_range=20.0).fit(lms, boxes, bearings, toward, cuts)
    for i, (lm, box, cut) in enumerate(seen):
        settings = ProjectiveSettings(max_range=20.0, clip=(0.0, 640.0))
        fit = ProjectiveFit(lm, cam, box, float(bearings[i]), toward[i], settings=settings, cut=cut).fit()
        if math.isfinite(fit.range_):
            assert batch.range_[i] == pytest.approx(fit.range_, rel=1e-6), (i, cut)
            assert batch.bearing_[i] == pytest.approx(fit.bearing_, abs=1e-7), (i, cut)
            assert batch.slope_[i] == pytest.approx(fit.slope_, rel=1e-4), (i, cut)
        elif math.isfinite(batch.range_[i]):  # the scalar fit's bearing steps lost it: check the fit
            fit.bearing_ = float(batch.bearing_[i])
            fit._frame()
            assert abs(fit._miss(batch.range_[i])) < 1e-6 and abs(fit._bearing_miss(batch.range_[i])) < 1e-8


def test_box_cut_at_a_corner_is_ranged():
    """A near armchair cut at the right and the bottom: the scalar fit's first bearing step (a whole
    one, its slope unknown) lost the crossing and it gated the box; solved together, range and bearing
    come out right."""
    site, cam = load_site("ward"), load_camera("robot-cam")
    lm = site.landmark("armchair")
    pose = Pose(lm.x - 2.2, lm.y - 1.7, math.atan2(1.7, 2.2) + 0.55)
    box = project_box(lm, cam, pose)
    assert box is not None and box.x2 >= cam.width - 1 and box.y2 >= cam.height - 1
    (r,) = range_boxes([DetectedBox("armchair", box)], cam, site, RangingSettings(), pose_hint=pose)
    true = lm.position - pose.position
    assert r.ok and "from its top edge" in r.offset_method, r.gate
    assert r.range == pytest.approx(np.hypot(*true), rel=1e-3)
    assert r.bearing == pytest.approx(math.atan2(true[1], true[0]) - pose.theta, abs=1e-4)
