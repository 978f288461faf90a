"""Shared fixtures: the bundled real data subsets and, when present, the full sets beside the repo."""

from __future__ import annotations

import hashlib
import os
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
    from workbench.cli import main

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
