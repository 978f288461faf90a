"""The ``lwb`` command. Each stage registers its own subcommands from its ``cli`` module.

Registration imports only argparse-level code: heavy imports (torch, onnxruntime, OpenCV) happen
inside the command handlers, so ``lwb --help`` is fast and ``lwb localize`` never imports torch.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from . import __version__
from .errors import WorkbenchError

# Order is the order of the help listing: the pipeline's stages, then the end-to-end jobs.
_REGISTRARS = (
    "workbench.datasets.cli",
    "workbench.training.cli",
    "workbench.export.cli",
    "workbench.localize.cli",
    "workbench.pipeline_cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lwb",
        description="Landmark Workbench: datasets, a small detector, ONNX export and camera localization.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _REGISTRARS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except WorkbenchError as exc:
        print(f"lwb {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lwb {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `lwb validate ... | head`: the reader left, which is not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
