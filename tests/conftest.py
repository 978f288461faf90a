"""Shared fixtures: the bundled real data subsets and, when present, the full sets beside the repo."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
DATA = TESTS / "data"
REALDATA = Path(os.environ.get("LWB_REALDATA", TESTS.parent.parent / "shared" / "realdata"))


@pytest.fixture(scope="session")
def raccoon_subset() -> Path:
    """10 raccoon images (annotations/ + images/ layout), 3 of them grayscale."""
    return DATA / "raccoon"


@pytest.fixture(scope="session")
def bccd_subset() -> Path:
    """10 BCCD images in the VOC devkit layout, two with zero-area boxes."""
    return DATA / "bccd" / "BCCD"


@pytest.fixture(scope="session")
def realdata() -> Path:
    """The full third-party sets; tests that need them are skipped when they are absent."""
    if not (REALDATA / "raccoon").is_dir():
        pytest.skip(f"full real data not found at {REALDATA}")
    return REALDATA


# ---- the safety suite's harness -------------------------------------------------------------------
# Every safety case runs one ``lwb`` command on a hostile input and asserts the same four things:
# the exit code; one error line naming the file, field and value (no traceback, short); that no
# input file changed (sha256 before and after); that nothing appeared under tmp_path outside the
# case's outputs. Use the ``guarded`` fixture:
#
#     result = guarded(["convert", ds, "--to", "yolo", out], inputs=[ds], outputs=[out])
#     result.expect_error(2, "x.xml", "bndbox")


def snapshot(paths: Iterable[Path]) -> dict[str, str]:
    """sha256 of every regular file under ``paths`` (links are hashed as their target text)."""
    digests: dict[str, str] = {}
    for root in paths:
        root = Path(root)
        files = [root] if not root.is_dir() else sorted(p for p in root.rglob("*"))
        for p in files:
            if p.is_symlink():
                digests[str(p)] = "link:" + os.readlink(p)
            elif p.is_file():
                digests[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return digests


def tree(root: Path) -> set[str]:
    """Every path under ``root`` (files, folders, links), relative to it."""
    return {str(p.relative_to(root)) for p in Path(root).rglob("*")}


@dataclass
class Result:
    code: int
    out: str
    err: str

    def expect_error(self, code: int = 2, *needles: str) -> None:
        """The command failed with ``code`` and one line naming each of ``needles``."""
        assert self.code == code, f"exit {self.code}, expected {code}\nstdout: {self.out}\nstderr: {self.err}"
        lines = [line for line in self.err.splitlines() if line.strip()]
        errors = [line for line in lines if ": error: " in line]
        assert len(errors) == 1, f"expected one error line, got:\n{self.err}"
        assert "Traceback" not in self.err, self.err
        assert len(errors[0]) < 600, f"error line is {len(errors[0])} characters long"
        for needle in needles:
            assert needle in errors[0], f"{needle!r} not in {errors[0]!r}"


def _run_guarded(
    argv: Sequence[str],
    *,
    inputs: Sequence[Path],
    outputs: Sequence[Path] = (),
    tmp_path: Path,
    capsys,
) -> Result:
    """Run ``lwb argv``; assert that ``inputs`` did not change and nothing appeared outside ``outputs``.

    ``tmp_path`` is the sandbox the case built its inputs in: any new path under it must lie
    under one of ``outputs``.
    """
    from workbench.app.cli import main

    before_inputs = snapshot(inputs)
    before_tree = tree(tmp_path)
    capsys.readouterr()
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    assert snapshot(inputs) == before_inputs, "an input file changed"
    allowed = [Path(o).resolve() for o in outputs]
    for rel in sorted(tree(tmp_path) - before_tree):
        p = (tmp_path / rel).resolve() if not (tmp_path / rel).is_symlink() else (tmp_path / rel)
        p = Path(os.path.abspath(p))
        inside = any(p == a or a in p.parents for a in allowed)
        assert inside, f"{rel} was written outside the outputs {[str(o) for o in outputs]}"
    return Result(code, captured.out, captured.err)


@pytest.fixture
def guarded(tmp_path, capsys):
    """``guarded(argv, inputs=[...], outputs=[...])``: run ``lwb argv`` under the safety checks."""

    def run(argv, *, inputs, outputs=()):
        return _run_guarded(argv, inputs=inputs, outputs=outputs, tmp_path=tmp_path, capsys=capsys)

    return run


# Prepended to the code of `without_torch`: a finder ahead of all others refuses torch, so every import
# of it (direct, indirect through another module, or inside a function) raises ImportError. (A None in
# sys.modules would do the same, but libraries that probe sys.modules for torch, as scipy does, break.)
_TORCH_BLOCKED = """\
import sys

class _NoTorch:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ModuleNotFoundError(f"torch is not installed here (blocked: {name})", name=name)

sys.meta_path.insert(0, _NoTorch())
"""
_TORCH_UNTOUCHED = """
mods = [m for m in sys.modules if m == "torch" or m.startswith("torch.")]
assert not mods, mods[:5]
print("ok")
"""


@pytest.fixture
def without_torch():
    """``without_torch(code)`` runs ``code`` in a fresh interpreter where torch cannot be imported
    (the robot's environment) and checks that it ran to the end and loaded nothing of torch."""

    def run(code: str) -> None:
        program = _TORCH_BLOCKED + textwrap.dedent(code) + _TORCH_UNTOUCHED
        res = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=180)
        assert res.returncode == 0, res.stderr[-3000:]
        assert res.stdout.strip().endswith("ok"), res.stdout[-2000:]

    return run


@pytest.fixture(autouse=True)
def _denormals_restored():
    """Training turns on torch's flush-denormal mode for the process (it made training up to 50x
    faster); turn it off after each test so that hypothesis, which refuses to run in that mode,
    sees the IEEE default whatever ran before it."""
    yield
    import sys

    if "torch" in sys.modules:
        sys.modules["torch"].set_flush_denormal(False)


@pytest.fixture
def huge_png():
    """``huge_png(path, side=50000)`` writes a PNG whose header declares side x side pixels (the file
    itself is a few bytes): what a decompression bomb looks like to a reader."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    def write(path: Path, side: int = 50000) -> Path:
        ihdr = struct.pack(">IIBBBBB", side, side, 8, 2, 0, 0, 0)
        path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
                         + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b""))
        return path

    return write


# ---- Ultralytics' own path rules ------------------------------------------------------------------
# Ultralytics is not a dependency, so the rules by which it loads a data.yaml are written out here, and
# every YOLO export the tests write can be held to them: ``loads_in_ultralytics(out, ds)``.
_ULTRALYTICS_IMAGE_SUFFIXES = {"bmp", "dng", "jpeg", "jpg", "mpo", "png", "tif", "tiff", "webp", "pfm",
                               "heic"}


def ultralytics_load(data_yaml: Path) -> tuple[list[str], dict[str, list[tuple[str, str]]]]:
    """What Ultralytics would load from ``data_yaml``, by its own rules (it is not a dependency, so
    they are written out here): ``check_det_dataset`` (``train`` and ``val`` keys required, ``names``
    or ``nc`` and their agreement, splits under ``path`` or the YAML's folder, a ``../x`` string that
    does not exist tried as ``x``), ``get_img_files`` (a folder's files recursively, a list file's
    lines with ``./`` meaning the list's folder) and ``img2label_paths`` (the last ``/images/``
    becomes ``/labels/``, the suffix ``.txt``). Returns (names, {split: [(image, label file)]});
    an AssertionError is what Ultralytics would refuse."""
    import glob

    import yaml

    data = yaml.safe_load(data_yaml.read_text())
    for k in ("train", "val"):
        if k not in data:
            assert k == "val" and "validation" in data, f"{data_yaml} '{k}:' key missing"
            data["val"] = data.pop("validation")
    assert "names" in data or "nc" in data, f"{data_yaml} key missing: either 'names' or 'nc' are required"
    if "names" in data and "nc" in data:
        assert len(data["names"]) == data["nc"], "'names' length and 'nc' must match"
    names = data.get("names") or [f"class_{i}" for i in range(data["nc"])]
    if isinstance(names, dict):
        assert sorted(names) == list(range(len(names))), f"names keys must be 0..n-1, not {sorted(names)}"
        names = [names[i] for i in range(len(names))]
    path = Path(data.get("path") or data_yaml.parent)  # a relative `path` is relative to the working folder
    assert path.exists(), f"dataset root {path} does not exist"
    splits: dict[str, list[tuple[str, str]]] = {}
    for k in ("train", "val", "test", "minival"):
        if not data.get(k):
            continue
        if isinstance(data[k], str):
            x = (path / data[k]).resolve()
            if not x.exists() and data[k].startswith("../"):
                x = (path / data[k][3:]).resolve()
            targets = [x]
        else:
            targets = [(path / x).resolve() for x in data[k]]
        files: list[str] = []
        for p in targets:
            if p.is_dir():
                files += glob.glob(str(p / "**" / "*.*"), recursive=True)
            else:
                assert p.is_file(), f"{k}: {p} does not exist"
                parent = str(p.parent) + os.sep
                files += [x.replace("./", parent) if x.startswith("./") else x
                          for x in p.read_text().strip().splitlines()]
        images = sorted(f for f in files if f.split(".")[-1].lower() in _ULTRALYTICS_IMAGE_SUFFIXES)
        assert images, f"{k}: no images found in {data[k]}"
        sa, sb = f"{os.sep}images{os.sep}", f"{os.sep}labels{os.sep}"
        splits[k] = [(im, sb.join(im.rsplit(sa, 1)).rsplit(".", 1)[0] + ".txt") for im in images]
    return names, splits


def _assert_loads_in_ultralytics(out: Path, ds) -> None:
    """Every image of the YOLO export ``out`` of ``ds`` is found, each with its label file and boxes."""
    names, splits = ultralytics_load(out / "data.yaml")
    assert names == list(ds.classes)
    found = {im for pairs in splits.values() for im, _ in pairs}
    assert len(found) == len(ds), f"Ultralytics finds {len(found)} of {len(ds)} images"
    rows: dict[str, int] = {}  # per image: a val that names the train images counts them once
    for pairs in splits.values():
        for im, label in pairs:
            assert os.path.isfile(label), f"no label for {im}: Ultralytics looks for {label}"
            lines = [line.split() for line in Path(label).read_text().splitlines() if line.strip()]
            assert all(len(t) == 5 and 0 <= int(t[0]) < len(names) for t in lines), label
            rows[im] = len(lines)
    assert sum(rows.values()) == ds.num_objects


@pytest.fixture
def loads_in_ultralytics():
    """``loads_in_ultralytics(out, ds)``: Ultralytics finds every image of the YOLO export ``out`` of
    ``ds``, with its label file and ``ds``'s number of boxes (see :func:`ultralytics_load`)."""
    return _assert_loads_in_ultralytics
