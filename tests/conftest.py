"""Shared fixtures: the bundled real data subsets and, when present, the full sets beside the repo."""

from __future__ import annotations

import os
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
