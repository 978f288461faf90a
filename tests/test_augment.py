"""Box-aware augmentation: box validity, determinism, no-flip classes, user pipelines, lwb augment."""

from __future__ import annotations

import hashlib
import json
import pickle
from pathlib import Path

import albumentations as A
import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.core.annotations import Box, ImageAnnotation, ObjectAnnotation
from workbench.core.errors import ConfigError, InputError
from workbench.datasets.augmentation.augmenter import Augmenter, derive_seed
from workbench.datasets.augmentation.pipelines import PRESETS, load_pipeline, preset_transforms
from workbench.datasets.cli import augment as cli_augment

W, H = 64, 48
RANDOM_PRESETS = ("light", "medium", "heavy", "photometric")
_AUGMENTERS = {p: Augmenter(p) for p in PRESETS}


def _image(seed: int = 0, w: int = W, h: int = H) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def _white_rect(box: list[int], w: int = 100, h: int = 80) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    x1, y1, x2, y2 = box
    img[y1:y2, x1:x2] = 255
    return img


def _tight_box(img: np.ndarray) -> list[int]:
    ys, xs = np.nonzero(img[..., 0] > 127)
    return [int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1]


BOXES = np.array([[5.0, 5.0, 20.5, 30.25], [30.0, 10.0, 60.0, 40.0], [0.0, 0.0, 64.0, 48.0]])
IDS = np.array([2, 0, 1])


# --- properties -------------------------------------------------------------------------------

@st.composite
def boxes_strategy(draw):
    n = draw(st.integers(0, 6))
    rows = []
    for _ in range(n):
        x1 = draw(st.floats(-8, W - 2, allow_nan=False))
        y1 = draw(st.floats(-8, H - 2, allow_nan=False))
        rows.append([x1, y1, max(x1, 0.0) + draw(st.floats(1, 30)), max(y1, 0.0) + draw(st.floats(1, 30))])
    return np.array(rows, dtype=np.float64).reshape(-1, 4)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(boxes=boxes_strategy(), preset=st.sampled_from(PRESETS), seed=st.integers(0, 2**32))
def test_boxes_stay_valid_inside_and_keep_their_classes(boxes, preset, seed):
    ids = np.arange(len(boxes))[::-1] * 3 + 1  # distinct ids reveal which boxes survived, in what order
    image, out_boxes, out_ids = _AUGMENTERS[preset].apply(_image(seed % 7), boxes, ids, seed=seed)
    h, w = image.shape[:2]
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert out_boxes.shape == (len(out_ids), 4) and out_boxes.dtype == np.float64
    assert np.isfinite(out_boxes).all()
    assert (out_boxes[:, 0] < out_boxes[:, 2]).all() and (out_boxes[:, 1] < out_boxes[:, 3]).all()
    assert (out_boxes[:, :2] >= 0).all() and (out_boxes[:, 2] <= w).all() and (out_boxes[:, 3] <= h).all()
    positions = [list(ids).index(i) for i in out_ids]  # every id comes from the input ...
    assert positions == sorted(positions)  # ... and survivors keep the input order
    again = _AUGMENTERS[preset].apply(_image(seed % 7), boxes, ids, seed=seed)
    assert again[0].tobytes() == image.tobytes()
    np.testing.assert_array_equal(again[1], out_boxes)
    np.testing.assert_array_equal(again[2], out_ids)


@pytest.mark.parametrize("preset", PRESETS)
def test_same_seed_byte_identical_across_instances(preset):
    a, b = Augmenter(preset), Augmenter(preset)
    for seed in (0, 1, 12345):
        ra, rb = a.apply(_image(), BOXES, IDS, seed=seed), b.apply(_image(), BOXES, IDS, seed=seed)
        assert ra[0].tobytes() == rb[0].tobytes()
        assert ra[1].tobytes() == rb[1].tobytes() and ra[2].tobytes() == rb[2].tobytes()


@pytest.mark.parametrize("preset", RANDOM_PRESETS)
def test_different_seeds_differ(preset):
    outs = {_AUGMENTERS[preset].apply(_image(), BOXES, IDS, seed=s)[0].tobytes() for s in range(6)}
    assert len(outs) >= 4


@pytest.mark.parametrize("preset", PRESETS)
def test_image_without_boxes(preset):
    for boxes in (np.zeros((0, 4)), []):
        image, out_boxes, out_ids = _AUGMENTERS[preset].apply(_image(), boxes, [], seed=3)
        assert image.dtype == np.uint8 and out_boxes.shape == (0, 4) and out_ids.shape == (0,)


def test_none_is_identity_and_returns_a_copy():
    img = _image()
    out, boxes, ids = Augmenter("none").apply(img, BOXES, IDS, seed=0)
    assert out.tobytes() == img.tobytes() and out is not img
    np.testing.assert_array_equal(boxes, BOXES)
    np.testing.assert_array_equal(ids, IDS)


def test_photometric_never_changes_boxes():
    aug = Augmenter("photometric")
    assert not aug.geometric and aug.preserves_box_heights
    boxes = np.array([[3.3, 4.7, 20.1, 30.9], [10.25, 0.0, 64.0, 47.5], [-5.0, 2.0, 10.0, 60.0]])
    changed = 0
    for seed in range(8):
        image, out, ids = aug.apply(_image(), boxes, [0, 1, 2], seed=seed)
        assert image.shape == (H, W, 3)
        np.testing.assert_array_equal(out, np.clip(boxes, 0, [W, H, W, H]))  # exact, only clipped
        np.testing.assert_array_equal(ids, [0, 1, 2])
        changed += image.tobytes() != _image().tobytes()
    assert changed >= 6


@pytest.mark.parametrize(
    ("preset", "geometric", "heights"),
    [("none", False, True), ("photometric", False, True), ("light", True, False), ("medium", True, False),
     ("heavy", True, False)],
)
def test_preset_kinds(preset, geometric, heights):
    aug = _AUGMENTERS[preset]
    assert (aug.geometric, aug.preserves_box_heights) == (geometric, heights)
    assert aug.describe()["preserves_box_heights"] is heights


def test_flip_only_pipeline_preserves_heights():
    aug = Augmenter(A.Compose([A.HorizontalFlip(p=1.0), A.RandomGamma(p=1.0)]))
    assert aug.geometric and aug.preserves_box_heights
    _, out, _ = aug.apply(_image(), BOXES, IDS, seed=0)
    np.testing.assert_allclose(out[:, 3] - out[:, 1], BOXES[:, 3] - BOXES[:, 1], atol=1e-4)


# --- the box convention against the pixels ----------------------------------------------------

@pytest.mark.parametrize(
    "transform",
    [A.HorizontalFlip(p=1), A.VerticalFlip(p=1), A.Affine(scale=0.5, p=1), A.Affine(scale=2.0, p=1),
     A.Affine(translate_px={"x": 7, "y": 3}, p=1), A.Affine(rotate=90, p=1), A.RandomRotate90(p=1)],
    ids=lambda t: type(t).__name__ + str(getattr(t, "scale", "")),
)
def test_pascal_voc_is_our_continuous_xyxy(transform):
    box = [10, 20, 30, 40]
    aug = Augmenter(A.Compose([transform]), min_visibility=0.0)
    image, out, _ = aug.apply(_white_rect(box), np.array([box], float), [0], seed=1)
    np.testing.assert_allclose(out[0], _tight_box(image), atol=0.5)


def test_flip_maps_x_to_width_minus_x():
    image, out, _ = Augmenter(A.Compose([A.HorizontalFlip(p=1)])).apply(
        _white_rect([0, 0, 10, 10]), np.array([[0.0, 0.0, 10.0, 10.0]]), [0], seed=0
    )
    np.testing.assert_array_equal(out, [[90.0, 0.0, 100.0, 10.0]])
    assert _tight_box(image) == [90, 0, 100, 10]


# --- seeding ----------------------------------------------------------------------------------

def test_transforms_draw_independently():
    # Compose(seed=...) alone seeds every transform alike, so these two flips would always fire together.
    aug = Augmenter(A.Compose([A.HorizontalFlip(p=0.5), A.VerticalFlip(p=0.5)]))
    combos = set()
    for seed in range(40):
        _, _, _, record = aug.run(_image(), BOXES, seed=seed)
        combos.add(tuple(sorted(r["name"] for r in record)))
    assert combos == {(), ("HorizontalFlip",), ("VerticalFlip",), ("HorizontalFlip", "VerticalFlip")}


def test_derive_seed_is_stable_and_distinct():
    assert derive_seed(7, 1, 2) == derive_seed(7, 1, 2)
    seeds = {derive_seed(7, i, k) for i in range(20) for k in range(5)}
    assert len(seeds) == 100 and all(0 <= s < 2**63 for s in seeds)


def test_negative_or_float_seed_refused():
    with pytest.raises(ConfigError, match=r"seed must be a non-negative integer\. Got -1 instead"):
        _AUGMENTERS["light"].apply(_image(), BOXES, IDS, seed=-1)
    with pytest.raises(ConfigError, match=r"seed must be a non-negative integer\. Got 1\.5 instead"):
        _AUGMENTERS["light"].apply(_image(), BOXES, IDS, seed=1.5)


# --- no-flip classes --------------------------------------------------------------------------

def _flipping_seed(aug: Augmenter) -> int:
    for seed in range(100):
        if any(r["name"] == "HorizontalFlip" for r in aug.run(_image(), BOXES, seed=seed)[3]):
            return seed
    raise AssertionError("no seed flips")


def test_no_flip_class_stops_the_flip_and_nothing_else():
    classes = ("shelf", "left_arrow", "sofa")
    aug = Augmenter("light", classes=classes, no_flip_classes=["left_arrow"])
    seed = _flipping_seed(aug)
    img = _image()
    _, flipped_boxes, _ = aug.apply(img, BOXES, [0, 2, 0], seed=seed)  # no no-flip class: flips
    _, kept_boxes, _ = aug.apply(img, BOXES, [0, 1, 0], seed=seed)  # a left arrow: no flip
    assert not np.allclose(flipped_boxes, kept_boxes)
    _, _, _, with_flip = aug.run(img, BOXES, seed=seed)
    _, _, _, without = aug.run(img, BOXES, seed=seed, no_flip=True)
    # the other transforms draw exactly the same parameters (their streams are their own)
    assert [r for r in with_flip if r["name"] != "HorizontalFlip"] == without


def test_no_flip_pixels():
    aug = Augmenter(A.Compose([A.HorizontalFlip(p=0.5)]), classes=["arrow", "box"], no_flip_classes=["arrow"])
    seed = _flipping_seed(aug)
    img = _image()
    flipped, _, _ = aug.apply(img, BOXES, [1, 1, 1], seed=seed)
    assert flipped.tobytes() == np.ascontiguousarray(img[:, ::-1]).tobytes()
    kept, boxes, _ = aug.apply(img, BOXES, [1, 0, 1], seed=seed)
    assert kept.tobytes() == img.tobytes()
    np.testing.assert_allclose(boxes, BOXES, atol=1e-4)


def test_no_flip_by_name_in_annotations():
    aug = Augmenter(A.Compose([A.HorizontalFlip(p=0.5)]), classes=["arrow", "box"], no_flip_classes=["arrow"])
    seed = _flipping_seed(aug)
    ann = _annotation([("arrow", [10, 10, 20, 20])])
    image, new = aug.apply_annotation(_image(), ann, seed=seed)
    assert image.tobytes() == _image().tobytes() and new.objects[0].box == Box(10, 10, 20, 20)


def test_mirror_transforms_listed():
    aug = Augmenter(A.Compose([A.HorizontalFlip(), A.Transpose(), A.VerticalFlip()]))
    assert aug.mirror_transforms == ("HorizontalFlip", "Transpose")


# --- visibility and annotations ---------------------------------------------------------------

SHIFT = A.Compose([A.Affine(translate_px={"x": 40, "y": 0}, p=1.0)])


def test_boxes_below_min_visibility_removed_with_their_ids():
    boxes = np.array([[20.0, 10.0, 40.0, 30.0], [0.0, 10.0, 10.0, 30.0]])
    _, out, ids = Augmenter(SHIFT).apply(_image(), boxes, [7, 3], seed=0)  # box 0 keeps 4/20 = 0.2
    np.testing.assert_allclose(out, [[40.0, 10.0, 50.0, 30.0]], atol=1e-4)
    np.testing.assert_array_equal(ids, [3])
    _, out, ids = Augmenter(SHIFT, min_visibility=0.1).apply(_image(), boxes, [7, 3], seed=0)
    np.testing.assert_allclose(out, [[60.0, 10.0, 64.0, 30.0], [40.0, 10.0, 50.0, 30.0]], atol=1e-4)
    np.testing.assert_array_equal(ids, [7, 3])


def _annotation(objects, w=W, h=H, **flags):
    return ImageAnnotation(
        path="img/a.jpg", width=w, height=h, split="train",
        objects=[ObjectAnnotation(name, Box(*box), **flags) for name, box in objects],
    )


def test_apply_annotation_keeps_flags_and_marks_clipped_boxes_truncated():
    ann = ImageAnnotation(path="img/a.jpg", width=W, height=H, split="train", attributes={"k": 1}, objects=[
        ObjectAnnotation("sign", Box(20, 10, 40, 30), difficult=True, attributes={"range_m": 2.5}),
        ObjectAnnotation("shelf", Box(0, 10, 10, 30), occluded=True),
        ObjectAnnotation("sofa", Box(58, 0, 64, 5)),  # leaves the image: removed
    ])
    image, new = Augmenter(SHIFT, min_visibility=0.1).apply_annotation(_image(), ann, seed=0)
    assert [o.class_name for o in new.objects] == ["sign", "shelf"]
    sign, shelf = new.objects
    assert sign.truncated and sign.difficult and dict(sign.attributes) == {"range_m": 2.5}
    assert not shelf.truncated and shelf.occluded
    assert sign.box.x2 == pytest.approx(64.0, abs=1e-4)
    assert (new.width, new.height, new.split, new.path) == (W, H, "train", "img/a.jpg")
    assert dict(new.attributes) == {"k": 1} and image.shape == (H, W, 3)


def test_apply_annotation_flip_does_not_mark_truncated():
    ann = _annotation([("a", [0, 0, 10, 10])])
    _, new = Augmenter(A.Compose([A.HorizontalFlip(p=1)])).apply_annotation(_image(), ann, seed=0)
    assert new.objects[0].box == Box(54, 0, 64, 10) and not new.objects[0].truncated


def test_apply_annotation_size_mismatch():
    with pytest.raises(InputError, match=r"img/a.jpg: size: image is 64x48 but its annotation says 10x10"):
        Augmenter("light").apply_annotation(_image(), _annotation([], w=10, h=10), seed=0)


# --- bad input --------------------------------------------------------------------------------

@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda a: a.apply(_image()[..., 0], BOXES, IDS, seed=0), r"image must be an \(H, W, 3\) uint8 RGB"),
        (lambda a: a.apply(_image().astype(np.float32), BOXES, IDS, seed=0), "float32"),
        (lambda a: a.apply(_image(), BOXES[:, :3], IDS, seed=0), r"boxes must have shape \(N, 4\)"),
        (lambda a: a.apply(_image(), BOXES, IDS[:2], seed=0),
         r"class_ids must have one id per box \(3 boxes\)"),
        (lambda a: a.apply(_image(), [[0, 0, np.nan, 4]], [0], seed=0),
         r"boxes\[0\]: box coordinates must be finite"),
        (lambda a: a.apply(_image(), [[1, 1, 5, 5], [5, 5, 5, 9]], [0, 0], seed=0),
         r"boxes\[1\]: box has no area inside the 64x48 image. Got \[5.0, 5.0, 5.0, 9.0\]"),
        (lambda a: a.apply(_image(), [[70, 5, 80, 9]], [0], seed=0), "no area inside the 64x48 image"),
    ],
)
def test_bad_input_raises(call, match):
    with pytest.raises(InputError, match=match):
        call(_AUGMENTERS["heavy"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"transform": "lite"}, r"preset must be one of .* Did you mean 'light'\?"),
        ({"transform": 3}, "transform must be a preset"),
        ({"min_visibility": 1.5}, r"min_visibility must be in \[0, 1\]. Got 1.5"),
        ({"min_area": -1}, "min_area must be >= 0"),
        ({"no_flip_classes": ["a"]}, "no_flip_classes needs classes"),
        ({"classes": ["arrow_left"], "no_flip_classes": ["arrow_lft"]},
         r"no-flip class is not in the class list. Did you mean 'arrow_left'\?"),
    ],
)
def test_bad_settings_raise(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        Augmenter(**kwargs)


# --- user pipelines, pickling, description ----------------------------------------------------

def _user_compose():
    return A.Compose([A.HorizontalFlip(p=0.5), A.Affine(scale=(0.8, 1.2), p=0.7), A.RandomGamma(p=0.5)])


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_pipeline_file_gives_the_same_output_as_the_compose(tmp_path, suffix):
    path = tmp_path / f"pipe{suffix}"
    A.save(_user_compose(), str(path), data_format=suffix[1:])
    from_file, from_obj = Augmenter(str(path)), Augmenter(_user_compose())
    for seed in range(4):
        a = from_file.apply(_image(), BOXES, IDS, seed=seed)
        b = from_obj.apply(_image(), BOXES, IDS, seed=seed)
        assert a[0].tobytes() == b[0].tobytes() and np.array_equal(a[1], b[1])
    assert from_file.describe()["source"] == {"kind": "file", "name": str(path)}


def test_python_pipeline_file(tmp_path):
    path = tmp_path / "pipe.py"
    path.write_text("import albumentations as A\n\n\ndef build():\n"
                    "    return A.Compose([A.VerticalFlip(p=1)])\n")
    image, out, _ = Augmenter(path).apply(_image(), BOXES[:1], [0], seed=0)
    assert image.tobytes() == np.ascontiguousarray(_image()[::-1]).tobytes()
    np.testing.assert_allclose(out, [[5.0, H - 30.25, 20.5, H - 5.0]], atol=1e-4)


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        ("p.yaml", "transforms: []\n", "expected an albumentations pipeline as written by A.save"),
        ("p.yaml", "transform: [unclosed\n", "not valid YAML"),
        ("p.yaml", "transform: {__class_fullname__: NoSuchFlip, p: 1}\n",
         "unknown albumentations transform. Got 'NoSuchFlip' instead"),
        ("p.json", "{", "not valid JSON"),
        ("p.json", "[1]", "must hold a mapping at top level"),
        ("p.py", "x = 1\n", r"build: a pipeline file must define build\(\)"),
        ("p.py", "def build():\n    return 3\n", "pipeline must be an albumentations Compose. Got 'int'"),
        ("p.txt", "", "pipeline file must end in .yaml, .yml, .json or .py"),
    ],
)
def test_bad_pipeline_files(tmp_path, name, text, match):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        Augmenter(str(path))


def test_missing_pipeline_file(tmp_path):
    with pytest.raises(InputError, match="pipeline file not found"):
        load_pipeline(tmp_path / "nope.yaml")


def test_user_compose_is_not_modified():
    compose = _user_compose()
    Augmenter(compose, min_visibility=0.9)
    assert "bboxes" not in compose.processors


@pytest.mark.parametrize("preset", ["heavy", "photometric"])
def test_pickle_round_trip_gives_the_same_output(preset):
    aug = Augmenter(preset, classes=["a", "b", "c"], no_flip_classes=["b"])
    clone = pickle.loads(pickle.dumps(aug))
    for seed in (0, 5):
        a, b = aug.apply(_image(), BOXES, IDS, seed=seed), clone.apply(_image(), BOXES, IDS, seed=seed)
        assert a[0].tobytes() == b[0].tobytes() and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])


def test_describe_is_json_and_fingerprints_the_pipeline():
    d = Augmenter("medium", classes=["x"], no_flip_classes=["x"], min_visibility=0.5).describe()
    assert json.loads(json.dumps(d, allow_nan=False)) == d
    assert d["source"] == {"kind": "preset", "name": "medium"} and d["min_visibility"] == 0.5
    assert d["no_flip_classes"] == ["x"] and d["mirror_transforms"] == ["HorizontalFlip"]
    assert d["fingerprint"] == Augmenter("medium", min_visibility=0.5).describe()["fingerprint"]
    assert d["fingerprint"] != Augmenter("medium").describe()["fingerprint"]  # box settings count
    assert d["fingerprint"] != Augmenter("heavy").describe()["fingerprint"]
    names = [t["__class_fullname__"] for t in d["pipeline"]["transform"]["transforms"]]
    assert names[:3] == ["HorizontalFlip", "Affine", "BBoxSafeRandomCrop"]


def test_recorded_params_are_json():
    _, _, _, record = Augmenter("heavy").run(_image(), BOXES, seed=2)
    assert record and json.loads(json.dumps(record, allow_nan=False)) == record


def test_cli_preset_list_matches():
    assert cli_augment.PRESETS == PRESETS
    assert preset_transforms("none") == []


# --- lwb augment ------------------------------------------------------------------------------

def _tree_hash(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _run_cli(*argv: str) -> int:
    from workbench.app.cli import main

    return main([str(a) for a in argv])


@pytest.fixture(scope="module")
def raccoon_augmented(tmp_path_factory, raccoon_subset):
    before = _tree_hash(raccoon_subset)
    out = tmp_path_factory.mktemp("aug") / "out"
    assert _run_cli("augment", raccoon_subset, "--copies", "2", out, "--seed", "4", "-q",
                    "--preset", "medium") == 0
    assert _tree_hash(raccoon_subset) == before  # the source is never modified
    return out


def test_augment_writes_k_copies_and_a_manifest(raccoon_augmented, raccoon_subset):
    from workbench.datasets.io import load_dataset

    src = load_dataset(raccoon_subset)
    out = load_dataset(raccoon_augmented)
    assert len(out) == 2 * len(src) and out.classes == src.classes
    manifest = json.loads((raccoon_augmented / "augment_manifest.json").read_text())
    assert manifest["copies"] == 2 and manifest["seed"] == 4 and len(manifest["images"]) == 20
    assert manifest["pipeline"]["source"] == {"kind": "preset", "name": "medium"}
    entry = manifest["images"][3]
    assert entry["source"] == src.images[1].path and entry["copy"] == 1
    assert entry["seed"] == derive_seed(4, 1, 1)
    assert {"applied", "kept", "objects_in", "objects_out", "output_name", "no_flip"} <= set(entry)
    for im in out:
        pixels = cv2.imread(str(out.image_path(im)))
        assert pixels.shape == (im.height, im.width, 3)  # grayscale sources come out RGB
        for obj in im.objects:
            assert 0 <= obj.box.x1 < obj.box.x2 <= im.width and 0 <= obj.box.y1 < obj.box.y2 <= im.height


def test_augment_is_reproducible(raccoon_augmented, raccoon_subset, tmp_path):
    assert _run_cli("augment", raccoon_subset, "-k", "2", tmp_path / "again", "--seed", "4", "-q",
                    "--preset", "medium") == 0
    first, second = _tree_hash(raccoon_augmented), _tree_hash(tmp_path / "again")
    images = [k for k in first if k.endswith(".jpg")]
    assert len(images) == 20 and all(first[k] == second[k] for k in images)


def test_augment_photometric_keeps_boxes_in_yolo(raccoon_subset, tmp_path):
    from workbench.datasets.io import load_dataset

    out = tmp_path / "photo"
    assert _run_cli("augment", raccoon_subset, "-k", "1", out, "--preset", "photometric", "--to", "yolo",
                    "-q", "--keep-original") == 0
    ds = load_dataset(out)
    assert ds.format == "yolo" and len(ds) == 20
    by_path = {Path(im.path).name: im for im in ds}
    for im in load_dataset(raccoon_subset):
        name = Path(im.path)
        twin = by_path[f"{name.stem}_aug0{name.suffix}"]
        assert [o.box.height for o in twin.objects] == pytest.approx([o.box.height for o in im.objects],
                                                                      abs=1e-3)


def test_augment_cli_errors(raccoon_subset, tmp_path, capsys):
    assert _run_cli("augment", raccoon_subset, "-k", "1", raccoon_subset / "out", "-q") == 2
    assert "OUT: output lies inside the input folder DATASET" in capsys.readouterr().err
    assert _run_cli("augment", raccoon_subset, "-k", "0", tmp_path / "o", "-q") == 2
    assert "copies must be a positive integer. Got 0 instead" in capsys.readouterr().err
    pipe = tmp_path / "p.yaml"
    A.save(_user_compose(), str(pipe), data_format="yaml")
    assert _run_cli("augment", raccoon_subset, "-k", "1", tmp_path / "o", "--preset", "light",
                    "--pipeline", pipe) == 2
    assert "give --preset or --pipeline, not both" in capsys.readouterr().err
    assert _run_cli("augment", raccoon_subset, "-k", "1", tmp_path / "o", "--no-flip", "racoon", "-q") == 2
    assert "Did you mean 'raccoon'?" in capsys.readouterr().err
    assert not (raccoon_subset / "out").exists()
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "old.jpg").write_bytes(b"")
    assert _run_cli("augment", raccoon_subset, "-k", "1", tmp_path / "full", "-q") == 2
    assert "full: output folder is not empty" in capsys.readouterr().err
    # old.jpg is not the workbench's: --overwrite refuses to delete it, and names it
    assert _run_cli("augment", raccoon_subset, "-k", "1", tmp_path / "full", "-q", "--overwrite") == 2
    assert "--overwrite replaces only files the workbench wrote" in capsys.readouterr().err
    (tmp_path / "full" / "old.jpg").unlink()
    assert _run_cli("augment", raccoon_subset, "-k", "1", tmp_path / "full", "-q") == 0
    assert _run_cli("augment", raccoon_subset, "-k", "2", tmp_path / "full", "-q", "--overwrite") == 0
    assert len(list((tmp_path / "full").rglob("*_aug1.jpg"))) == 10  # the second run replaced the first


def test_one_augmenter_shared_by_threads_stays_deterministic():
    from concurrent.futures import ThreadPoolExecutor

    aug = Augmenter("heavy")
    expected = [aug.apply(_image(), BOXES, IDS, seed=s)[0].tobytes() for s in range(12)]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda s: aug.apply(_image(), BOXES, IDS, seed=s)[0].tobytes(), range(12)))
    assert got == expected


@pytest.mark.parametrize("preset", ["light", "medium", "heavy"])
def test_preset_scaling_keeps_the_aspect_ratio(preset):
    aug = Augmenter(preset)
    scales = []
    for seed in range(12):
        _, _, _, record = aug.run(_image(), BOXES, seed=seed)
        scales += [t["params"]["scale"] for t in record if t["name"] == "Affine"]
    assert scales and all(s["x"] == s["y"] for s in scales)
    assert len({s["x"] for s in scales}) > 1  # it does scale
