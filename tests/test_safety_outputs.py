"""Safety suite, outputs: no write escapes OUT, no input is overwritten, --overwrite deletes only what
the workbench wrote, folder outputs are atomic, symlinks lead only to real images, and what cannot be
read safely (FIFOs, huge images, a full disk) is refused in one line.

Each case runs a real ``lwb`` command through the ``guarded`` fixture (tests/conftest.py): exit code,
one error line naming the file/field/value, sha256 of every input unchanged, nothing new outside OUT.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import stat
from pathlib import Path

import pytest

from workbench.core.errors import InputError
from workbench.core.output_folders import MANIFEST_NAME, output_folder, write_manifest

RACCOON = Path(__file__).parent / "data" / "raccoon"


@pytest.fixture
def ds(tmp_path: Path) -> Path:
    """A 3-image copy of the raccoon subset (annotations/ + images/), inside the sandbox."""
    root = tmp_path / "ds"
    for sub in ("annotations", "images"):
        (root / sub).mkdir(parents=True)
    for i in (1, 2, 3):
        shutil.copy(RACCOON / "annotations" / f"raccoon-{i}.xml", root / "annotations")
        shutil.copy(RACCOON / "images" / f"raccoon-{i}.jpg", root / "images")
    return root


# --- 3. an output that is an input, or lies inside an input folder, is refused before any work -------

def _same_file_cases(tmp_path: Path, ds: Path) -> dict[str, tuple[list[str], list[Path], str, str]]:
    """name -> (argv, inputs, the output argument named, the input argument named)."""
    ckpt = tmp_path / "best.pt"
    ranges = tmp_path / "r.csv"
    cam = tmp_path / "cam.yaml"
    poses = ds / "poses.csv"
    for f in (ckpt, ranges, cam, poses):
        f.write_text("x\n")
    img = ds / "images" / "raccoon-1.jpg"
    return {
        "export --out the checkpoint": (["export", ckpt, "--out", ckpt], [ckpt], "--out", "MODEL"),
        "preview onto an image": (["preview", ds, img], [ds], "OUT", "DATASET"),
        "localize --out into the dataset": (["localize", "--annotations", ds, "--site", "ward", "--camera",
                                              "robot-cam", "--out", poses], [ds], "--out", "--annotations"),
        "validate --json into the dataset": (["validate", ds, "--json", ds / "x.xml"], [ds], "--json", "SRC"),
        "trilaterate --out the ranges": (["trilaterate", "--ranges", ranges, "--site", "ward", "--out",
                                          ranges], [ranges], "--out", "--ranges"),
        "calibrate-ranging --out the camera": (["calibrate-ranging", ds, "--site", "ward", "--camera", cam,
                                                "--out", cam], [ds, cam], "--out", "--camera"),
        "stats --out the dataset": (["stats", ds, "--out", ds], [ds], "--out", "SRC"),
        "predict into the image folder": (["predict", ckpt, ds / "images", "--out", ds / "images" / "p"],
                                          [ds, ckpt], "--out", "IMAGES"),
        "train into the dataset": (["train", ds, "--out", ds / "run"], [ds], "--out", "DATA"),
        # a file read from a folder the workbench wrote (a render's poses.csv) makes it an input folder
        "evaluate-poses into the dataset": (["evaluate-poses", poses, poses, "--out", ds / "eval"],
                                            [ds], "--out", "ESTIMATES"),
        "convert into the source": (["convert", ds, "--to", "yolo", ds / "yolo"], [ds], "OUT", "SRC"),
        "split into the source": (["split", ds, ds / "split"], [ds], "OUT", "SRC"),
        "augment into the source": (["augment", ds, "-k", "1", ds / "aug"], [ds], "OUT", "DATASET"),
        "validate --fix into the source": (["validate", ds, "--fix", ds / "fixed"], [ds], "--fix", "SRC"),
        "one file for two outputs": (["validate", ds, "--json", tmp_path / "a", "--csv", tmp_path / "a"],
                                     [ds], "--csv", ""),
    }


CASES = ["export --out the checkpoint", "preview onto an image", "localize --out into the dataset",
         "validate --json into the dataset", "trilaterate --out the ranges",
         "calibrate-ranging --out the camera",
         "stats --out the dataset", "predict into the image folder", "train into the dataset",
         "evaluate-poses into the dataset", "convert into the source", "split into the source",
         "augment into the source", "validate --fix into the source", "one file for two outputs"]


@pytest.mark.parametrize("case", CASES)
def test_an_output_that_is_an_input_is_refused_before_any_work(case, tmp_path, ds, guarded):
    argv, inputs, out_arg, in_arg = _same_file_cases(tmp_path, ds)[case]
    write_manifest(ds, "synth")  # as a render would leave it
    r = guarded(argv, inputs=[*inputs, tmp_path / "best.pt", tmp_path / "r.csv", tmp_path / "cam.yaml"])
    r.expect_error(2, f"{out_arg}:", in_arg, "never modified" if in_arg else "also the output")


def test_a_hard_link_to_an_input_counts_as_the_input(tmp_path, guarded):
    ckpt = tmp_path / "best.pt"
    ckpt.write_bytes(b"weights")
    os.link(ckpt, tmp_path / "alias.onnx")
    guarded(["export", ckpt, "--out", tmp_path / "alias.onnx"], inputs=[tmp_path]).expect_error(
        2, "--out: output is the input MODEL")


# --- 4. --overwrite removes only what the workbench wrote ---------------------------------------------

def _foreign(out: Path) -> list[Path]:
    files = [out / "notes.txt", out / "config.yaml", out / "images" / "my_holiday_photo.jpg"]
    for f in files:
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("mine")
    return files


OVERWRITE_CASES = {
    "convert": lambda ds, out: ["convert", ds, "--to", "yolo", out, "--overwrite", "-q"],
    "validate --fix": lambda ds, out: ["validate", ds, "--fix", out, "--overwrite", "-q"],
    "augment": lambda ds, out: ["augment", ds, "-k", "1", out, "--overwrite", "-q"],
    "synth": lambda ds, out: ["synth", "ward", "robot-cam", out, "--images", "1", "--overwrite",
                              "--no-progress"],
}


@pytest.mark.parametrize("command", sorted(OVERWRITE_CASES))
def test_overwrite_refuses_a_folder_holding_files_it_did_not_write(command, tmp_path, ds, guarded):
    out = tmp_path / "out"
    mine = _foreign(out)
    r = guarded(OVERWRITE_CASES[command](ds, out), inputs=[ds, out], outputs=[])
    r.expect_error(2, str(out), "--overwrite replaces only files the workbench wrote", "3 others",
                   "notes.txt")
    assert all(f.read_text() == "mine" for f in mine)


@pytest.mark.slow
@pytest.mark.parametrize("command", sorted(OVERWRITE_CASES))
def test_overwrite_replaces_an_earlier_output_exactly(command, tmp_path, ds, capsys):
    from workbench.app.cli import main

    out = tmp_path / "out"
    argv = [str(a) for a in OVERWRITE_CASES[command](ds, out)]
    first = [a for a in argv if a != "--overwrite"]
    assert main(first) in (0, 1)  # validate --fix exits 1 for what no fix resolves
    assert (out / MANIFEST_NAME).is_file()
    assert main(first) == 2 and "output folder is not empty" in capsys.readouterr().err
    (out / "stale.txt").write_text("left by hand")
    assert main(argv) == 2 and "stale.txt" in capsys.readouterr().err
    (out / "stale.txt").unlink()
    assert main(argv) in (0, 1)
    assert not [p for p in tmp_path.iterdir() if ".lwb-" in p.name]  # no build folder, no lock left


REPORT_CASES = {  # report folders: a rerun replaces the command's own earlier output, nothing else
    "stats --out": lambda ds, out: ["stats", ds, "--out", out, "-q"],
    "split": lambda ds, out: ["split", ds, out, "-q"],
}


@pytest.mark.parametrize("command", sorted(REPORT_CASES))
def test_report_folders_replace_only_their_own_output(command, tmp_path, ds, capsys):
    from workbench.app.cli import main

    out = tmp_path / "out"
    argv = [str(a) for a in REPORT_CASES[command](ds, out)]
    assert main(argv) == 0 and (out / MANIFEST_NAME).is_file()
    assert main(argv) == 0  # a rerun replaces its own files
    (out / "notes.txt").write_text("mine")
    assert main(argv) == 2 and "notes.txt" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine"


# --- 5. folder outputs are atomic ----------------------------------------------------------------------

def test_a_failed_convert_leaves_no_output(tmp_path, ds, guarded):
    (ds / "images" / "raccoon-3.jpg").unlink()  # the third image's annotation names a missing file
    r = guarded(["convert", ds, "--to", "voc", tmp_path / "out", "-q"], inputs=[ds])
    assert r.code != 0
    assert not (tmp_path / "out").exists()  # no empty Annotations/ or JPEGImages/ either


def test_an_interrupted_convert_leaves_nothing_that_looks_complete(tmp_path, ds, monkeypatch, capsys):
    from workbench.app.cli import main
    from workbench.core import io_utils

    calls = []

    def dying_copy(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise KeyboardInterrupt  # as a kill would, half-way through the images
        return real_copy(src, dst)

    real_copy = io_utils.atomic_copy
    monkeypatch.setattr(io_utils, "atomic_copy", dying_copy)
    assert main(["convert", str(ds), "--to", "yolo", str(tmp_path / "out"), "-q"]) == 130
    assert not (tmp_path / "out").exists()
    monkeypatch.setattr(io_utils, "atomic_copy", real_copy)
    assert main(["convert", str(ds), "--to", "yolo", str(tmp_path / "out"), "-q"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "out"]


def test_a_second_run_into_the_same_out_is_refused_while_the_first_writes(tmp_path, ds, guarded):
    out = tmp_path / "out"
    with output_folder(out, command="test") as build:  # the first run, still writing
        (build / "half.txt").write_text("...")
        r = guarded(["convert", ds, "--to", "yolo", out, "-q"], inputs=[ds], outputs=[out])
        r.expect_error(2, str(out), "another lwb run is writing this output folder now")
    assert (out / "half.txt").is_file() and len(os.listdir(out)) == 2  # the first run's files alone


def test_a_build_folder_left_by_a_killed_run_is_swept(tmp_path, ds, capsys):
    from workbench.app.cli import main

    stale = tmp_path / ".out.lwb-build-abc123"
    stale.mkdir()
    (stale / "x.jpg").write_bytes(b"half")
    assert main(["convert", str(ds), "--to", "coco", str(tmp_path / "out"), "-q"]) == 0
    assert not stale.exists()


def test_disk_full_is_one_line_and_leaves_no_partial_output(tmp_path, ds, monkeypatch, guarded):
    from workbench.core import io_utils

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device", str(dst))

    monkeypatch.setattr(io_utils, "atomic_copy", full)
    r = guarded(["convert", ds, "--to", "voc", tmp_path / "out", "-q"], inputs=[ds])
    r.expect_error(2, "no space left on device while writing", "raccoon-1.jpg")
    assert not (tmp_path / "out").exists()


def test_output_folder_is_renamed_in_only_on_success(tmp_path):
    out = tmp_path / "o"
    with pytest.raises(RuntimeError), output_folder(out) as build:
        (build / "a.txt").write_text("a")
        raise RuntimeError("boom")
    assert not out.exists() and os.listdir(tmp_path) == []
    with output_folder(out) as build:
        (build / "a.txt").write_text("a")
    assert sorted(os.listdir(out)) == [MANIFEST_NAME, "a.txt"]


# --- 2. symbolic links: followed to real images only ---------------------------------------------------

@pytest.fixture
def leaky(tmp_path: Path, ds: Path) -> Path:
    """ds with images/raccoon-1.jpg a link to a secret text file outside it (as to /etc/passwd)."""
    secret = tmp_path / "secret" / "passwd"
    secret.parent.mkdir()
    secret.write_text("root:x:0:0:root:/root:/bin/bash\n")
    (ds / "images" / "raccoon-1.jpg").unlink()
    (ds / "images" / "raccoon-1.jpg").symlink_to(secret)
    return ds


@pytest.mark.parametrize("command", ["convert", "augment"])
def test_a_link_to_a_file_that_is_no_image_is_never_copied(command, tmp_path, leaky, guarded):
    out = tmp_path / "out"
    argv = (["convert", leaky, "--to", "yolo", out] if command == "convert" else
            ["augment", leaky, "-k", "1", out])
    r = guarded([*argv, "-q"], inputs=[leaky, tmp_path / "secret"])
    assert r.code != 0 and "Traceback" not in r.err
    assert "raccoon-1.jpg" in r.err
    assert not out.exists()
    copies = [p for p in tmp_path.rglob("*") if p.is_file() and not p.is_symlink() and "secret" not in p.parts
              and "root:x:0" in p.read_text(errors="ignore")]
    assert not copies


def test_validate_names_the_link_to_a_non_image(leaky, capsys):
    from workbench.app.cli import main

    assert main(["validate", str(leaky), "-q"]) == 1
    from workbench.datasets.validation.validate import validate

    found = [f for f in validate(leaky).findings if f.code == "image_undecodable"]
    assert len(found) == 1 and "not an image by its content" in found[0].message


def test_links_to_real_images_are_followed_and_counted(tmp_path, ds, capsys):
    from workbench.app.cli import main

    linked = tmp_path / "linked"
    assert main(["convert", str(ds), "--to", "yolo", str(linked), "--link", "symlink", "-q"]) == 0
    capsys.readouterr()
    assert main(["validate", str(linked), "-q"]) == 0  # a link to a real image is no fatal finding
    assert main(["convert", str(linked), "--to", "voc", str(tmp_path / "back"), "-q"]) == 0
    printed = capsys.readouterr().out
    assert "3 images are symbolic links leading outside the source folder (followed" in printed
    assert len(list((tmp_path / "back" / "JPEGImages").glob("*.jpg"))) == 3
    # lwb validate's checks run first: each refused link is a fatal finding, listed (exit 1, as validate)
    strict = ["convert", str(linked), "--to", "voc", str(tmp_path / "strict"), "--no-follow-symlinks"]
    assert main(strict) == 1
    assert "through a symbolic link (--no-follow-symlinks)" in capsys.readouterr().err
    assert not (tmp_path / "strict").exists()


def test_an_images_folder_linked_to_shared_storage_is_read(tmp_path, ds, capsys):
    from workbench.app.cli import main

    shared = tmp_path / "shared_images"
    shutil.move(ds / "images", shared)
    (ds / "images").symlink_to(shared, target_is_directory=True)
    assert main(["validate", str(ds), "-q"]) == 0
    assert main(["convert", str(ds), "--to", "coco", str(tmp_path / "c"), "-q"]) == 0
    assert main(["validate", str(ds), "-q", "--no-follow-symlinks"]) == 1


# --- 8. what cannot be read safely: FIFOs, images too large to decode ---------------------------------

@pytest.mark.parametrize("command", ["preview", "stats", "validate --decode", "augment"])
def test_an_image_too_large_is_refused_from_its_header(command, tmp_path, ds, guarded, huge_png):
    shutil.copy(ds / "annotations" / "raccoon-1.xml", ds / "annotations" / "huge.xml")
    text = (ds / "annotations" / "huge.xml").read_text().replace("raccoon-1.jpg", "huge.png")
    (ds / "annotations" / "huge.xml").write_text(text.replace("<width>650</width>", "<width>50000</width>")
                                                 .replace("<height>417</height>", "<height>50000</height>"))
    huge_png(ds / "images" / "huge.png")
    out = tmp_path / "out"
    argv = {"preview": ["preview", ds, out / "p.png"], "stats": ["stats", ds, "--out", out],
            "validate --decode": ["validate", ds, "--decode"],
            "augment": ["augment", ds, "-k", "1", out, "-q"]}
    r = guarded(argv[command], inputs=[ds], outputs=[out])
    assert "Traceback" not in r.err
    if command == "preview":  # the image is left out, named in a warning; the others are drawn
        warning = [line for line in r.err.splitlines() if ": warning: " in line]
        assert r.code == 0 and len(warning) == 1
        assert "huge.png" in warning[0] and "above the limit" in warning[0]
        assert "1 unreadable image not shown" in r.out and (out / "p.png").is_file()
    elif command == "stats":  # stats goes on, and counts the image it could not hash
        assert r.code == 0 and "not hashed: images/huge.png" in r.out
    elif command == "augment":  # a fatal finding, listed, and nothing written
        r.expect_error(1, "huge.png", "50000 x 50000", "above the limit")
        assert not out.exists()
    else:
        assert r.code == 1 and "huge.png" in r.out and "above the limit" in r.out


@pytest.mark.parametrize("command", ["preview", "validate", "convert"])
def test_a_fifo_named_like_an_image_never_hangs(command, tmp_path, ds, guarded):
    (ds / "images" / "raccoon-2.jpg").unlink()
    os.mkfifo(ds / "images" / "raccoon-2.jpg")
    out = tmp_path / "out"
    argv = {"preview": ["preview", ds, out / "p.png"], "validate": ["validate", ds],
            "convert": ["convert", ds, "--to", "yolo", out, "-q"]}[command]
    r = guarded(argv, inputs=[ds / "annotations"], outputs=[out])  # (sha256 of a FIFO would block too)
    # preview leaves the image out with a warning and draws the others; the rest stop on it
    assert r.code in ((0,) if command == "preview" else (1, 2)) and "Traceback" not in r.err
    assert "raccoon-2.jpg" in r.out + r.err and "not a regular file" in r.out + r.err


def test_read_bgr_refuses_from_the_header(tmp_path, monkeypatch, huge_png):
    from workbench.core.images import read_bgr

    with pytest.raises(InputError, match=r"huge\.png: image is 50000 x 50000 = 2500 megapixels, above the "
                                         r"limit of 100 \(set LWB_MAX_IMAGE_PIXELS"):
        read_bgr(huge_png(tmp_path / "huge.png"))
    monkeypatch.setenv("LWB_MAX_IMAGE_PIXELS", "100")
    with pytest.raises(InputError, match=r"raccoon-1\.jpg: image is 650 x 417"):
        read_bgr(RACCOON / "images" / "raccoon-1.jpg")


def test_disk_full_while_rendering_is_one_line_and_leaves_no_output(tmp_path, monkeypatch, guarded):
    from workbench.datasets.synth import records

    def full(path, data):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(records, "atomic_write_bytes", full)
    out = tmp_path / "ward"
    r = guarded(["synth", "ward", "robot-cam", out, "--images", "2", "--no-progress"], inputs=[])
    r.expect_error(2, "no space left on device while writing", "ward-s0-000000.jpg")
    assert sorted(os.listdir(tmp_path)) == []


def test_an_option_given_with_an_equals_sign_is_named_as_an_option(tmp_path, guarded):
    ckpt = tmp_path / "best.pt"
    ckpt.write_bytes(b"weights")
    r = guarded(["export", ckpt, f"--out={ckpt}"], inputs=[ckpt])
    r.expect_error(2, "--out: output is the input MODEL")


# --- 9. a folder is replaced only by the command that wrote it -----------------------------------------
# `lwb evaluate-poses`, `report`, `stats` and `split` replace their own earlier output without a flag;
# any manifest used to count, so they deleted a whole `lwb synth` dataset. Each case writes into a
# rendered dataset W (or into W/voc, a part of it) and must leave it as it was.

@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    """A 6-frame `lwb synth --mode path` walk through the ward (images, VOC, YOLO, COCO, poses.csv)."""
    from workbench.app.cli import main

    root = tmp_path_factory.mktemp("rendered") / "W"
    assert main(["synth", "ward", "robot-cam", str(root), "--images", "6", "--mode", "path",
                 "--no-progress"]) == 0
    return root


@pytest.fixture
def w(tmp_path: Path, rendered: Path) -> Path:
    """A copy of the rendered walk, with its manifests, inside the sandbox."""
    return Path(shutil.copytree(rendered, tmp_path / "W"))


def _into_another(tmp_path: Path, w: Path, ds: Path) -> dict[str, tuple[list, Path]]:
    """name -> (argv, the folder written into); inputs are copies outside W."""
    truth = Path(shutil.copy(w / "poses.csv", tmp_path / "truth.csv"))
    est = Path(shutil.copy(w / "poses.csv", tmp_path / "est.csv"))
    ann = Path(shutil.copytree(w / "voc", tmp_path / "ann"))
    (ann / MANIFEST_NAME).unlink()
    model = tmp_path / "model.onnx"
    model.write_bytes(b"not a model")
    dets = tmp_path / "dets.jsonl"
    dets.write_text('{"frame": 0, "detections": []}\n')
    track = ["track", "ward", "robot-cam", "--detections", dets, "--quiet"]
    return {
        "evaluate-poses --out W": (["evaluate-poses", est, truth, "--out", w], w),
        "evaluate-poses --out W/voc": (["evaluate-poses", est, truth, "--out", w / "voc"], w / "voc"),
        "report into W": (["report", "--model", model, "--annotations", ann, "--truth", truth, "--site",
                           "ward", "--camera", "robot-cam", w], w),
        "track --out W/voc --overwrite": ([*track, "--out", w / "voc", "--overwrite"], w / "voc"),
        "track --out W --overwrite": ([*track, "--out", w, "--overwrite"], w),
        "stats --out W": (["stats", ds, "--out", w, "-q"], w),
        "split into W/yolo": (["split", ds, w / "yolo", "-q"], w / "yolo"),
        "convert --overwrite into W/voc": (["convert", ds, "--to", "voc", w / "voc", "--overwrite", "-q"],
                                           w / "voc"),
        "convert --overwrite into W": (["convert", ds, "--to", "yolo", w, "--overwrite", "-q"], w),
        "augment --overwrite into W": (["augment", ds, "-k", "1", w, "--overwrite", "-q"], w),
        "validate --fix --overwrite into W/coco": (["validate", ds, "--fix", w / "coco", "--overwrite", "-q"],
                                                   w / "coco"),
        "synth --overwrite into W/yolo": (["synth", "ward", "robot-cam", w / "yolo", "--images", "1",
                                           "--overwrite", "--no-progress"], w / "yolo"),
        "predict --out W": (["predict", model, ann / "JPEGImages", "--out", w], w),
        "val --out W": (["val", model, ann, "--out", w], w),
    }


INTO_ANOTHER = ["evaluate-poses --out W", "evaluate-poses --out W/voc", "report into W",
                "track --out W/voc --overwrite", "track --out W --overwrite", "stats --out W",
                "split into W/yolo", "convert --overwrite into W/voc", "convert --overwrite into W",
                "augment --overwrite into W", "validate --fix --overwrite into W/coco",
                "synth --overwrite into W/yolo", "predict --out W", "val --out W"]


@pytest.mark.parametrize("case", INTO_ANOTHER)
def test_a_folder_another_command_wrote_is_never_replaced(case, tmp_path, w, ds, guarded):
    argv, target = _into_another(tmp_path, w, ds)[case]
    inputs = [w, ds, tmp_path / "truth.csv", tmp_path / "est.csv", tmp_path / "ann"]
    r = guarded(argv, inputs=inputs, outputs=[])
    part = target != w
    why = "part of the lwb synth output" if part else "written by lwb synth"
    r.expect_error(2, str(target), why, "choose another folder")
    assert (w / "voc" / "JPEGImages").is_dir() and len(list((w / "images").iterdir())) == 6


def test_the_refusal_names_both_commands(tmp_path, w, capsys):
    from workbench.app.cli import main

    shutil.copy(w / "poses.csv", tmp_path / "truth.csv")
    truth = str(tmp_path / "truth.csv")
    assert main(["evaluate-poses", truth, truth, "--out", str(w)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"lwb evaluate-poses: error: {w}: output folder was written by lwb synth, not lwb " \
                  "evaluate-poses; choose another folder"


def test_a_rerun_replaces_its_own_report_folder(tmp_path, w, capsys):
    from workbench.app.cli import main

    truth = shutil.copy(w / "poses.csv", tmp_path / "truth.csv")
    out = tmp_path / "eval"
    argv = ["evaluate-poses", str(truth), str(truth), "--out", str(out)]
    assert main(argv) == 0 and main(argv) == 0  # its own earlier output, replaced without a flag
    assert json.loads((out / MANIFEST_NAME).read_text())["tool"] == "lwb evaluate-poses"
    (out / "notes.txt").write_text("mine")
    assert main(argv) == 2 and "notes.txt" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize(("tool", "command", "allowed"), [
    ("lwb synth", "synth", True),
    ("lwb synth --mode calibration-board", "synth", True),  # options do not make another command
    ("lwb convert --to voc", "convert --to yolo", True),
    ("lwb synth", "evaluate-poses", False),
    ("lwb report", "stats", False),
    ("lwb", "track", False),  # a manifest naming no command
])
def test_check_output_folder_compares_the_commands(tmp_path, tool, command, allowed):
    from workbench.core.output_folders import check_output_folder

    out = tmp_path / "out"
    out.mkdir()
    (out / "a.txt").write_text("a")
    (out / MANIFEST_NAME).write_text(json.dumps({"tool": tool, "files": ["a.txt"]}))
    if allowed:
        check_output_folder(out, overwrite=True, command=command)
        with pytest.raises(InputError, match="output folder is not empty"):
            check_output_folder(out, overwrite=False, command=command)
    else:
        written = r"output folder was written by (lwb \w+|an unknown lwb command), not lwb .*choose another"
        with pytest.raises(InputError, match=written):
            check_output_folder(out, overwrite=True, command=command)


def test_a_part_of_an_output_is_refused_for_every_command_but_a_new_folder_beside_it_is_not(tmp_path):
    from workbench.core.output_folders import check_not_another_output

    parent = tmp_path / "W"
    (parent / "voc" / "Annotations").mkdir(parents=True)
    (parent / "voc" / "Annotations" / "a.xml").write_text("<a/>")
    write_manifest(parent, "synth")
    for command in ("synth", "convert", "track"):
        with pytest.raises(InputError, match=r"W/voc: output folder is part of the lwb synth output .*W; "):
            check_not_another_output(parent / "voc", command)
        with pytest.raises(InputError, match="is part of the lwb synth output"):
            check_not_another_output(parent / "voc" / "Annotations", command)
    check_not_another_output(parent / "eval", "evaluate-poses")  # nothing of W's there: W is left whole


def test_demo_refuses_an_output_of_another_command(tmp_path, w, guarded):
    guarded(["demo", w, "--quick"], inputs=[w]).expect_error(2, str(w), "written by lwb synth, not lwb demo")


def test_train_refuses_an_output_of_another_command(tmp_path, w, ds, guarded):
    r = guarded(["train", ds, "--out", w], inputs=[w, ds])
    r.expect_error(2, str(w), "written by lwb synth, not lwb train")


# --- 10. a file is replaced only with --overwrite; what is not a regular file is never renamed over ------

@pytest.fixture(scope="module")
def board_views(tmp_path_factory) -> Path:
    """Four rendered photos of a 9x6 chessboard (25 mm squares): calibrate-camera's input."""
    from workbench.app.cli import main

    root = tmp_path_factory.mktemp("board") / "B"
    assert main(["synth", "-", "robot-cam", str(root), "--mode", "calibration-board", "--images", "4",
                 "--floor-images", "0", "--no-progress"]) == 0
    return root / "views"


CALIBRATE = ["calibrate-camera", "{views}", "--inner", "9x6", "--square", "25mm", "--quiet"]


def _file_cases(tmp_path: Path, views: Path, w: Path, ds: Path) -> dict[str, tuple[list, Path, str]]:
    """name -> (argv, the user's file it would replace, the option named in the refusal)."""
    cal = [views if a == "{views}" else a for a in CALIBRATE]
    mine = tmp_path / "mine"
    ranges = tmp_path / "ranges.csv"
    ranges.write_text("image,landmark,range\na,fridge,2.0\na,shelf,3.0\n")
    ckpt = tmp_path / "best.pt"
    ckpt.write_bytes(b"not a checkpoint")
    loc = ["localize", "--annotations", w / "voc", "--site", "ward", "--camera", "robot-cam", "--quiet"]
    return {
        "calibrate-camera --out": ([*cal, "--out", mine / "cam.yaml"], mine / "cam.yaml", "--out"),
        "calibrate-camera's plot beside --out": ([*cal, "--out", mine / "cam.yaml"], mine / "cam.png",
                                                 "--plot (the default, beside --out)"),
        "calibrate-camera --plot": ([*cal, "--out", tmp_path / "c.yaml", "--plot", mine / "p.png"],
                                    mine / "p.png", "--plot"),
        "calibrate-camera --json": ([*cal, "--out", tmp_path / "c.yaml", "--json", mine / "c.json"],
                                    mine / "c.json", "--json"),
        "localize --out": ([*loc, "--out", mine / "poses.csv"], mine / "poses.csv", "--out"),
        "localize --ranges-out": ([*loc, "--out", tmp_path / "p.csv", "--ranges-out", mine / "r.csv"],
                                  mine / "r.csv", "--ranges-out"),
        "trilaterate --out": (["trilaterate", "--ranges", ranges, "--site", "ward", "--out", mine / "t.csv",
                               "--quiet"], mine / "t.csv", "--out"),
        "validate --json": (["validate", ds, "--json", mine / "v.json", "-q"], mine / "v.json", "--json"),
        "validate --csv": (["validate", ds, "--csv", mine / "v.csv", "-q"], mine / "v.csv", "--csv"),
        "preview OUT": (["preview", ds, mine / "grid.png"], mine / "grid.png", "OUT"),
        "export --out": (["export", ckpt, "--out", mine / "m.onnx"], mine / "m.onnx", "--out"),
        "export's report beside --out": (["export", ckpt, "--out", mine / "m.onnx"], mine / "m.json",
                                         "--out"),
    }


FILE_CASES = ["calibrate-camera --out", "calibrate-camera's plot beside --out", "calibrate-camera --plot",
              "calibrate-camera --json", "localize --out", "localize --ranges-out", "trilaterate --out",
              "validate --json", "validate --csv", "preview OUT", "export --out",
              "export's report beside --out"]


@pytest.mark.parametrize("case", FILE_CASES)
def test_an_existing_file_is_replaced_only_with_overwrite(case, tmp_path, board_views, w, ds, guarded):
    argv, existing, option = _file_cases(tmp_path, board_views, w, ds)[case]
    existing.parent.mkdir(exist_ok=True)
    existing.write_text("the user's own file\n")
    r = guarded(argv, inputs=[existing, w, ds, board_views], outputs=[])
    r.expect_error(2, str(existing), f"{option}: output file exists; pass --overwrite")
    assert existing.read_text() == "the user's own file\n"


@pytest.mark.parametrize("case", ["calibrate-camera --out", "calibrate-camera's plot beside --out",
                                  "localize --out", "validate --json"])
def test_overwrite_replaces_the_named_file_and_nothing_else(case, tmp_path, board_views, w, ds, capsys):
    from workbench.app.cli import main

    argv, existing, _ = _file_cases(tmp_path, board_views, w, ds)[case]
    existing.parent.mkdir(exist_ok=True)
    existing.write_text("the user's own file\n")
    note = existing.parent / "notes.txt"
    note.write_text("mine")
    assert main([str(a) for a in argv] + ["--overwrite"]) in (0, 1)  # validate: 1 for its findings
    assert existing.read_bytes() != b"the user's own file\n" and note.read_text() == "mine"


def test_calibrate_camera_never_replaces_the_board_sets_truth(tmp_path, board_views, guarded):
    board = Path(shutil.copytree(board_views.parent, tmp_path / "B"))
    argv = [board / "views" if a == "{views}" else a for a in CALIBRATE]
    r = guarded([*argv, "--out", board / "truth.yaml"], inputs=[board])
    r.expect_error(2, "truth.yaml", "--out: output file exists")


def _calibrate_argv(views: Path, *rest) -> list[str]:
    return [str(views if a == "{views}" else a) for a in CALIBRATE] + [str(a) for a in rest]


def test_a_link_is_followed_and_kept(tmp_path, board_views, capsys):
    from workbench.app.cli import main

    real = tmp_path / "cameras" / "real.yaml"
    real.parent.mkdir()
    real.write_text("old\n")
    link = tmp_path / "cam.yaml"
    link.symlink_to(real)
    assert main(_calibrate_argv(board_views, "--out", link)) == 2  # a link to a file is that file
    assert "output file exists" in capsys.readouterr().err and real.read_text() == "old\n"
    assert main(_calibrate_argv(board_views, "--out", link, "--overwrite")) == 0
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_text().startswith("name: cam")
    dangling = tmp_path / "new.yaml"
    dangling.symlink_to(tmp_path / "cameras" / "made.yaml")
    assert main(_calibrate_argv(board_views, "--out", dangling)) == 0
    assert dangling.is_symlink() and (tmp_path / "cameras" / "made.yaml").is_file()


def test_a_fifo_with_a_reader_is_written_through(tmp_path, board_views, capsys):
    import threading

    from workbench.app.cli import main

    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    try:
        code = main(_calibrate_argv(board_views, "--out", tmp_path / "c.yaml", "--json", fifo))
    finally:
        reader.join(10)
        if reader.is_alive():  # the command never opened it: release the reader
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            reader.join(10)
    assert code == 0, capsys.readouterr().err
    assert json.loads(got[0])["image_size"] == [640, 480]
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


@pytest.mark.parametrize("command", ["localize", "calibrate-camera --json"])
def test_a_fifo_nobody_reads_is_refused_in_one_line(command, tmp_path, board_views, w, guarded):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    argv = (["localize", "--annotations", w / "voc", "--site", "ward", "--camera", "robot-cam", "--out", fifo,
             "--quiet"] if command == "localize" else
            _calibrate_argv(board_views, "--out", tmp_path / "c.yaml", "--json", fifo))
    r = guarded(argv, inputs=[w], outputs=[tmp_path / "c.yaml", tmp_path / "c.png"])
    r.expect_error(2, str(fifo), "output is a FIFO that no process reads")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_a_link_to_standard_output_is_written_through_and_kept(tmp_path, board_views, capfd):
    from workbench.app.cli import main

    link = tmp_path / "out.json"
    link.symlink_to("/dev/stdout")
    assert main(_calibrate_argv(board_views, "--out", tmp_path / "c.yaml", "--json", link)) == 0
    printed = capfd.readouterr().out
    assert printed.startswith("{") and "wrote " in printed.splitlines()[-1]  # the JSON first, in order
    assert json.loads(printed[: printed.index("\n}\n") + 2])["image_size"] == [640, 480]
    assert link.is_symlink() and os.readlink(link) == "/dev/stdout"


def test_a_character_device_is_written_through(tmp_path, board_views, capsys):
    from workbench.app.cli import main

    device = tmp_path / "null"
    try:  # a node of its own for the null device: the real /dev/null is never at stake
        os.mknod(device, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except (PermissionError, OSError):
        pytest.skip("cannot create a device node here")
    assert main(_calibrate_argv(board_views, "--out", device, "--json", device)) == 0
    assert stat.S_ISCHR(os.lstat(device).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null"]  # no null.png beside it
    assert "wrote " + str(device) in capsys.readouterr().out


def test_dev_null_stays_a_device(tmp_path, w, capsys):
    from workbench.app.cli import main
    from workbench.core.io_utils import output_kind

    before = os.stat("/dev/null")
    assert stat.S_ISCHR(before.st_mode) and output_kind("/dev/null") == "stream"  # written through
    argv = ["localize", "--annotations", w / "voc", "--site", "ward", "--camera", "robot-cam", "--out",
            "/dev/null", "--ranges-out", "/dev/null", "--quiet"]
    assert main([str(a) for a in argv]) == 0
    after = os.stat("/dev/null")
    assert stat.S_ISCHR(after.st_mode) and after.st_rdev == before.st_rdev and after.st_ino == before.st_ino


@pytest.mark.parametrize(("make", "message"), [
    ("folder", "output must be a file; it is an existing folder"),
    ("dash", "'-' (standard output) is not an output of this option"),
])
def test_an_output_that_cannot_be_a_file_is_refused(make, message, tmp_path, w, guarded):
    target = tmp_path / "d" if make == "folder" else "-"
    if make == "folder":
        target.mkdir()
    argv = ["localize", "--annotations", w / "voc", "--site", "ward", "--camera", "robot-cam", "--out",
            target, "--quiet"]
    guarded(argv, inputs=[w]).expect_error(2, "--out", message)


def test_validate_still_writes_to_standard_output(ds, capsys):
    from workbench.app.cli import main

    assert main(["validate", str(ds), "--json", "-"]) == 0
    assert json.loads(capsys.readouterr().out)["summary"]


def test_check_output_file_unit(tmp_path):
    from workbench.core.io_utils import beside, check_output_file, output_kind

    f = tmp_path / "a.yaml"
    check_output_file(f, overwrite=False, field="--out")  # new
    f.write_text("x")
    with pytest.raises(InputError, match=r"a\.yaml: --out: output file exists; pass --overwrite"):
        check_output_file(f, overwrite=False, field="--out")
    check_output_file(f, overwrite=True, field="--out")
    check_output_file("-", overwrite=False, stdout=True)
    assert output_kind(f) == "file" and output_kind(tmp_path) == "folder"
    assert output_kind(tmp_path / "n") == "new"
    assert beside(f, ".png") == tmp_path / "a.png" and beside("-", ".png") is None
    assert beside("/dev/null", ".png") is None  # never /dev/null.png


def test_a_link_into_a_part_of_an_output_is_that_part(tmp_path, w, ds, guarded):
    (tmp_path / "alias").symlink_to(w / "voc", target_is_directory=True)
    r = guarded(["convert", ds, "--to", "voc", tmp_path / "alias", "--overwrite", "-q"], inputs=[w, ds])
    r.expect_error(2, "alias", "part of the lwb synth output")


@pytest.mark.parametrize("which", ["--out", "the plot beside --out"])
def test_calibrate_refuses_to_replace_a_users_file(which, tmp_path, w, guarded):
    mine = tmp_path / ("cam.yaml" if which == "--out" else "cam.png")
    mine.write_text("mine")
    r = guarded(["calibrate-ranging", w / "voc", "--site", "ward", "--camera", "robot-cam", "--out",
                 tmp_path / "cam.yaml"], inputs=[w, mine])
    r.expect_error(2, str(mine), "output file exists; pass --overwrite")


def test_a_folder_output_that_is_a_fifo_is_refused(tmp_path, ds, guarded):
    fifo = tmp_path / "out"
    os.mkfifo(fifo)
    r = guarded(["stats", ds, "--out", fifo, "-q"], inputs=[ds])
    r.expect_error(2, str(fifo), "output must be a folder; it is a device, a FIFO or a socket")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_a_closed_descriptor_is_one_line(tmp_path):
    from workbench.core.io_utils import atomic_write_text

    r, w = os.pipe()
    os.close(r)
    os.close(w)  # w is now a descriptor of nobody's
    with pytest.raises(InputError, match=rf"/dev/fd/{w}: output cannot be opened for writing"):
        atomic_write_text(f"/dev/fd/{w}", "x")


FOLDER_COMMANDS = {  # commands whose OUT is a folder: (argv builder, the message)
    "train": lambda ds, f: ["train", ds, "--out", f],
    "stats": lambda ds, f: ["stats", ds, "--out", f, "-q"],
    "split": lambda ds, f: ["split", ds, f, "-q"],
    "convert": lambda ds, f: ["convert", ds, "--to", "yolo", f, "--overwrite", "-q"],
    "synth": lambda ds, f: ["synth", "ward", "robot-cam", f, "--images", "1", "--overwrite", "--no-progress"],
    "evaluate-poses": lambda ds, f: ["evaluate-poses", ds / "est.csv", ds / "est.csv", "--out", f],
}


@pytest.mark.parametrize("command", sorted(FOLDER_COMMANDS))
def test_a_folder_output_that_is_a_users_file_is_refused(command, tmp_path, ds, guarded):
    (ds / "est.csv").write_text("image,x,y\na,1,2\n")
    mine = tmp_path / "mine.txt"
    mine.write_text("mine")
    r = guarded(FOLDER_COMMANDS[command](ds, mine), inputs=[ds, mine])
    r.expect_error(2, "mine.txt", "output must be a folder")
    assert mine.read_text() == "mine"
