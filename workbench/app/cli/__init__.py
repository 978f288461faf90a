"""The ``lwb`` command. Each stage registers its own subcommands from its ``cli`` module.

Registration imports only argparse-level code: heavy imports (torch, onnxruntime, OpenCV) happen
inside the command handlers, so ``lwb --help`` is fast and ``lwb localize`` never imports torch.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from workbench import __version__
from workbench.core.errors import WorkbenchError

# Order is the order of the help listing: the pipeline's stages, then the end-to-end jobs.
_REGISTRARS = (
    "workbench.datasets.cli",
    "workbench.training.cli",
    "workbench.export.cli",
    "workbench.localize.cli",
    "workbench.app.cli.track",
    "workbench.app.cli.autolabel",
    "workbench.app.cli.pipeline",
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


# The arguments that name what a command writes; every other argument that names an existing path is
# an input. One rule covers every command, so a new command cannot forget it.
OUTPUT_ARGS = ("out", "json", "csv", "fix", "ranges_out", "plot")
# Arguments read and then written again on purpose: a resumed training run continues its own folder.
_CONTINUED_ARGS = ("resume",)
# Arguments naming a dataset: a data.yaml or COCO JSON given there stands for the folder holding it.
_DATASET_ARGS = ("src", "data", "dataset", "val_data", "captures", "annotations", "merge")


def io_paths(args: argparse.Namespace, argv: Sequence[str] = ()) -> tuple[dict[str, list[Path]],
                                                                         dict[str, Path]]:
    """The inputs (by argument) and outputs of a parsed command line, for the overwrite guard."""
    inputs: dict[str, list[Path]] = {}
    outputs: dict[str, Path] = {}
    for name, value in vars(args).items():
        if name in ("func", "command", *_OUTPUT_KINDS) or name in _CONTINUED_ARGS or value is None:
            continue
        values = value if isinstance(value, list | tuple) else [value]
        paths = [Path(v) for v in values if isinstance(v, str | Path) and str(v) not in ("", "-")]
        label = _label(name, argv)
        if name in OUTPUT_ARGS:
            if paths:
                outputs[label] = paths[0]
            continue
        existing = [p for p in paths if _exists(p)]
        if name in _DATASET_ARGS:
            existing += [p.parent for p in existing if p.is_file()]
        existing += [folder for p in existing if p.is_file() and (folder := _workbench_folder(p))]
        if existing:
            inputs[label] = existing
    return inputs, outputs


def _label(name: str, argv: Sequence[str]) -> str:
    """The argument as the user wrote it: an option (``--out``) or a positional (``OUT``)."""
    flag = f"--{name.replace('_', '-')}"
    given = any(a == flag or a.startswith(f"{flag}=") for a in argv)
    return flag if given else name.upper()


# A command that writes files names their arguments with ``set_defaults(file_outputs=(...))`` (and
# those where '-' is standard output with ``stdout_outputs``): an existing file there is replaced only
# with --overwrite, a device or FIFO is written through, all checked before any work.
_OUTPUT_KINDS = ("file_outputs", "stdout_outputs")


def check_file_outputs(args: argparse.Namespace, argv: Sequence[str] = ()) -> None:
    from workbench.core.io_utils import check_output_file

    overwrite = bool(getattr(args, "overwrite", False))
    for name in getattr(args, "file_outputs", ()):
        check_output_file(getattr(args, name, None), overwrite=overwrite, field=_label(name, argv),
                          stdout=name in getattr(args, "stdout_outputs", ()))


def _workbench_folder(path: Path) -> Path | None:
    """The nearest folder above ``path`` that the workbench wrote (it holds a manifest): a file read
    from a rendered dataset makes that whole dataset an input."""
    from workbench.core.output_folders import MANIFEST_NAME

    for folder in Path(os.path.abspath(path)).parents:
        if (folder / MANIFEST_NAME).is_file():
            return folder
    return None


def _exists(path: Path) -> bool:
    try:
        return path.exists()
    except (OSError, ValueError):  # a name too long for the file system, a NUL byte
        return False


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        from workbench.core.io_utils import refuse_overwriting_inputs

        refuse_overwriting_inputs(*io_paths(args, argv))
        check_file_outputs(args, argv)
        return int(args.func(args) or 0)
    except WorkbenchError as exc:
        print(f"lwb {args.command}: error: {exc}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 2))  # 1: fatal findings listed above, as lwb validate
    except KeyboardInterrupt:
        print(f"lwb {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `lwb validate ... | head`: the reader left, which is not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
