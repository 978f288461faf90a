"""Folder outputs: built beside OUT, renamed in, replaced only when the workbench wrote them.

:func:`output_folder` builds a folder in a hidden sibling and renames it in at the end;
:func:`appending_folder` writes into a folder its caller owns. Both list what they wrote in a
manifest (:data:`MANIFEST_NAME`), and :func:`check_output_folder` lets ``--overwrite`` replace only
an earlier output of the same command whose every file is listed there.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from workbench import __version__
from workbench.core.errors import InputError
from workbench.core.io_utils import _BUILD_TAG, _umask, atomic_write_json, enospc_names

MANIFEST_NAME = ".lwb-manifest.json"
_OLD_TAG, _LOCK_TAG = ".lwb-old-", ".lwb-lock"


def _manifest(out: Path) -> dict[str, Any] | None:
    """The manifest the workbench wrote into ``out`` (with its ``files`` list), or None without one."""
    manifest = out / MANIFEST_NAME
    if not manifest.is_file():
        return None
    try:
        data = json.loads(manifest.read_text(encoding="utf-8"))
    except (ValueError, OSError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("files"), list) else None


def _manifest_files(out: Path) -> set[str] | None:
    """The files the workbench wrote into ``out`` (from its manifest), or None without one."""
    data = _manifest(out)
    return None if data is None else {str(f) for f in data["files"]}


def _tool(data: dict[str, Any]) -> str:
    """The command a manifest names, as ``lwb synth`` (its options left out), "" when it names none."""
    words = str(data.get("tool", "")).split()
    if len(words) < 2 or words[0] != "lwb" or words[1].startswith("-"):
        return ""
    return f"lwb {words[1]}"


def _as_tool(command: str) -> str:
    """``"convert --to voc"`` as a manifest's tool is compared: ``lwb convert``."""
    words = command.split()
    return f"lwb {words[0]}" if words else ""


def check_not_another_output(out: str | Path, command: str) -> None:
    """Refuse ``out`` when another command wrote it, or when it is a part of an output of the
    workbench (``W/voc`` of a ``lwb synth`` dataset ``W``): replacing either would delete what that
    command wrote. ``command`` is the one about to write (``"evaluate-poses"``); the same command
    may replace its own output (see :func:`check_output_folder`)."""
    shown = Path(out)
    out = Path(os.path.realpath(out))  # a link into W/voc is W/voc
    mine = _as_tool(command)
    for folder in out.parents:
        data = _manifest(folder)
        if data is None:
            continue
        rel = out.relative_to(folder).as_posix()
        if any(str(f) == rel or str(f).startswith(rel + "/") for f in data["files"]):
            owner = _tool(data) or "an unknown lwb command"
            raise InputError(f"output folder is part of the {owner} output {folder}; replacing it would "
                             "break that output: choose another folder", file=shown, show_value=False)
    data = _manifest(out) if out.is_dir() else None
    if data is not None and _tool(data) != mine:
        owner = _tool(data) or "an unknown lwb command"
        raise InputError(f"output folder was written by {owner}, not {mine or 'this command'}; choose "
                         "another folder", file=shown, show_value=False)


def _files_under(root: Path) -> list[str]:
    """Every file or link under ``root`` (relative POSIX paths); folders are not listed."""
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        base = Path(dirpath)
        for name in filenames + [d for d in dirnames if (base / d).is_symlink()]:
            found.append((base / name).relative_to(root).as_posix())
    return sorted(found)


def check_output_folder(out: str | Path, *, overwrite: bool, command: str,
                        flag: str = "--overwrite") -> None:
    """Refuse ``out`` before any work unless it is new, empty, or (with ``overwrite``) an earlier
    output of the same ``command`` and of nothing else.

    ``overwrite`` replaces a folder only when its manifest says ``command`` wrote it (``lwb
    evaluate-poses`` never replaces a ``lwb synth`` dataset, ``lwb track`` never the ``voc/`` folder
    inside one: :func:`check_not_another_output`) and every file in it is listed there: a note, a
    photo or a config the user put in OUT is never deleted. Report commands pass ``overwrite=True``:
    a rerun replaces their own earlier report, and nothing else.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        what = "an existing file" if out.is_file() else "a device, a FIFO or a socket"
        raise InputError(f"output must be a folder; it is {what}", file=out, show_value=False)
    check_not_another_output(out, command)
    if not out.is_dir():
        return
    present = [f for f in _files_under(out) if f != MANIFEST_NAME]
    if not present and not (out / MANIFEST_NAME).exists() and not any(out.iterdir()):
        return
    if not overwrite:
        raise InputError(
            f"output folder is not empty: files of an earlier run would mix with this one (pass {flag} "
            f"to replace an earlier output of {_as_tool(command) or 'this command'})", file=out,
            show_value=False)
    ours = _manifest_files(out)
    foreign = present if ours is None else [f for f in present if f not in ours]
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        why = "it has no workbench manifest" if ours is None else "they are not in its workbench manifest"
        raise InputError(
            f"{flag} replaces only files the workbench wrote, and this folder holds {len(foreign)} others "
            f"({why}): {shown}; move them or choose another folder", file=out, show_value=False)


@contextlib.contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out`` (a lock file beside it) so two runs never mix their files."""
    import fcntl

    lock = out.parent / f".{out.name}{_LOCK_TAG}"
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise InputError("another lwb run is writing this output folder now; wait for it or choose "
                             "another folder", file=out, show_value=False) from None
        # the holder before us may have removed the file between our open and our lock: lock anew
        with contextlib.suppress(FileNotFoundError):
            if os.stat(lock).st_ino == os.fstat(fd).st_ino:
                break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)
        os.close(fd)


def _sweep(out: Path) -> None:
    """Remove build folders of earlier runs into ``out`` that were killed (we hold the lock now)."""
    for stale in out.parent.glob(f".{out.name}{_BUILD_TAG}*"):
        shutil.rmtree(stale, ignore_errors=True)
    for stale in out.parent.glob(f".{out.name}{_OLD_TAG}*"):
        shutil.rmtree(stale, ignore_errors=True)


def write_manifest(folder: str | Path, command: str, *, exclude: Iterable[str] = ()) -> None:
    """List every file in ``folder`` (less ``exclude``) in its manifest: what ``--overwrite`` may
    later remove."""
    folder = Path(folder)
    skip = {MANIFEST_NAME, *exclude}
    files = [f for f in _files_under(folder) if f not in skip]
    atomic_write_json(folder / MANIFEST_NAME, {"tool": f"lwb {command}".strip(),
                                               "workbench_version": __version__, "files": files})


@contextlib.contextmanager
def output_folder(out: str | Path, *, overwrite: bool = False, command: str = "") -> Iterator[Path]:
    """Build a folder output in a sibling temporary folder and rename it to ``out`` at the end.

    Yields the build folder: write everything there. On success a manifest of the files is added
    and the folder replaces ``out`` (a new, empty or, with ``overwrite``, an earlier workbench
    output: see :func:`check_output_folder`). On any failure, a kill included, ``out`` is as it
    was: an interrupted run leaves only a hidden ``.OUT.lwb-build-*`` folder, which the next run
    into ``out`` removes. A second run into the same ``out`` meanwhile is refused.
    """
    out = Path(os.path.abspath(out))
    if out.is_symlink() and out.is_dir():
        out = Path(os.path.realpath(out))
    check_output_folder(out, overwrite=overwrite, command=command)
    with enospc_names(out):
        out.parent.mkdir(parents=True, exist_ok=True)
    with _exclusive(out):
        check_output_folder(out, overwrite=overwrite, command=command)  # again, now that it is locked
        _sweep(out)
        build = Path(tempfile.mkdtemp(prefix=f".{out.name}{_BUILD_TAG}", dir=out.parent))
        try:
            with enospc_names(out):
                yield build
                write_manifest(build, command)
            os.chmod(build, 0o777 & ~_umask())  # mkdtemp makes it 0700
            _swap_in(build, out)
        except BaseException:
            shutil.rmtree(build, ignore_errors=True)
            raise


@contextlib.contextmanager
def appending_folder(out: str | Path, *, command: str = "") -> Iterator[Path]:
    """Write into ``out`` as it is (for callers that own it), then list what the workbench wrote.

    Files that were there before and not in an earlier manifest stay out of the manifest, so a
    later ``--overwrite`` still refuses to delete them.
    """
    out = Path(out)
    ours = _manifest_files(out) if out.is_dir() else set()
    foreign = [f for f in _files_under(out) if f not in (ours or set()) and f != MANIFEST_NAME] \
        if out.is_dir() else []
    out.mkdir(parents=True, exist_ok=True)
    with enospc_names(out):
        yield out
        write_manifest(out, command, exclude=foreign)


def _swap_in(build: Path, out: Path) -> None:
    if not out.exists():
        os.rename(build, out)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}{_OLD_TAG}", dir=out.parent))
    os.rename(out, old / "out")
    try:
        os.rename(build, out)
    except BaseException:
        os.rename(old / "out", out)
        raise
    shutil.rmtree(old, ignore_errors=True)
