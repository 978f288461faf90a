"""The namespace mapping of pyproject.toml: every package folder reaches the wheel, and the test run
imports the installed ``workbench`` only, never the stage folders under their bare names."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
STAGES = {"datasets": "workbench.datasets", "training": "workbench.training", "export": "workbench.export",
          "localize": "workbench.localize", "workbench": "workbench"}


def _package_folders() -> set[str]:
    """Import names of every folder holding an __init__.py under the mapped top-level folders."""
    names = set()
    for folder, name in STAGES.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            names.add(".".join((name, *rel)))
    return names


def test_the_repository_root_is_not_on_sys_path():
    # `python -m pytest` would put it there, and `import datasets` would then find ./datasets: the clash
    # with Hugging Face `datasets` that the mapping exists to prevent (make test runs the pytest script)
    assert str(ROOT) not in [str(Path(p).resolve()) for p in sys.path if p]
    for bare in ("datasets", "localize", "export", "training"):
        spec = importlib.util.find_spec(bare)
        assert spec is None or ROOT not in Path(spec.origin or "").parents, bare


def test_the_workbench_stages_are_the_installed_ones():
    import workbench.localize.ranging.boxes as ranging

    assert Path(ranging.__file__).resolve() == ROOT / "localize" / "ranging" / "boxes.py"
    # one Observation class, not two
    assert "localize.ranging" not in sys.modules and "localize.ranging.boxes" not in sys.modules


@pytest.mark.slow
def test_a_wheel_built_from_the_tree_holds_every_package_folder(tmp_path):
    # built from a copy: setuptools writes build/ and *.egg-info into the tree it builds
    tree = tmp_path / "tree"
    shutil.copytree(ROOT, tree, ignore=shutil.ignore_patterns(".git", ".venv", "build", "*.egg-info", "data",
                                                            "__pycache__", ".*_cache", "demo_out", "runs"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp_path), str(tree)], check=True, capture_output=True, timeout=300)
    (wheel,) = tmp_path.glob("*.whl")
    with zipfile.ZipFile(wheel) as zf:
        packaged = {str(Path(n).parent).replace("/", ".") for n in zf.namelist() if n.endswith("__init__.py")}
        presets = [n for n in zf.namelist()
                   if n.startswith("workbench/core/presets/") and n.endswith(".yaml")]
    missing = _package_folders() - packaged
    assert not missing, f"package folders left out of the wheel (add them to pyproject.toml): {missing}"
    assert presets, "the preset YAML files are package data"
