"""Check the import-linter contracts of pyproject.toml ([tool.importlinter]) against the tree.

import-linter (grimp) finds a package's modules by walking its folder, and `workbench.datasets` lives
in ./datasets, mapped in by setuptools' package-dir: walking ./workbench finds none of the stages. So
this builds, in a temporary folder, a `workbench/` of links that mirrors the installed names
(workbench/datasets -> ./datasets, ...), and runs lint-imports with that folder first on the path.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MAPPED = {"datasets": "datasets", "training": "training", "export": "export", "localize": "localize"}


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="lwb-layers-") as tmp:
        tree = Path(tmp) / "workbench"
        tree.mkdir()
        for entry in (ROOT / "workbench").iterdir():
            if entry.name != "__pycache__":
                (tree / entry.name).symlink_to(entry)
        for name, folder in MAPPED.items():
            (tree / name).symlink_to(ROOT / folder, target_is_directory=True)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([tmp, os.environ.get("PYTHONPATH", "")])}
        lint = Path(sys.executable).with_name("lint-imports")
        command = [str(lint), "--no-cache", str(ROOT / "pyproject.toml")]
        return subprocess.run(command, cwd=tmp, env=env).returncode


if __name__ == "__main__":
    sys.exit(main())
