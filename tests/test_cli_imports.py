"""``lwb --help`` stays fast: registering every subcommand loads neither numpy nor torch nor OpenCV."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def test_help_imports_no_numpy():
    code = textwrap.dedent("""
        import sys
        import workbench.app.cli as cli
        try:
            cli.main(["--help"])
        except SystemExit:
            pass
        print([m for m in ("numpy", "torch", "cv2", "pandas", "onnxruntime") if m in sys.modules])
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.splitlines()[-1] == "[]", out
