"""Safe file output: atomic writes and paths that cannot escape an output folder."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path, PurePosixPath
from typing import IO, Any

from .errors import InputError


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", encoding: str | None = "utf-8") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on success it replaces ``path`` in one step.

    An interrupted run leaves the old file (or none), never a half-written one. There is no fsync:
    it made copying 10,000 small images take 48 s instead of 5 s, and it guards against a power cut,
    not against an interrupted run.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    binary = "b" in mode
    try:
        # mkstemp creates the file 0600; give it the mode a plain open() would (0666 less the umask)
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, mode, encoding=None if binary else encoding) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_open(path, "w") as fh:
        fh.write(text)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, ensure_ascii=False, allow_nan=False) + "\n")


def atomic_copy(src: str | Path, dst: str | Path) -> None:
    with open(src, "rb") as fin, atomic_open(dst, "wb") as fout:
        shutil.copyfileobj(fin, fout)


def safe_join(root: str | Path, relative: str, *, source: str | Path | None = None) -> Path:
    """``root / relative``, refusing any path that would land outside ``root``.

    ``relative`` comes from untrusted annotation files (``../../x.jpg``, ``/etc/passwd``,
    ``C:\\x``); such a path raises :class:`InputError` naming the file it came from.
    """
    rel = PurePosixPath(relative.replace("\\", "/"))
    if rel.is_absolute() or (rel.parts and rel.parts[0].endswith(":")) or ".." in rel.parts:
        raise InputError(
            "path would escape the output folder", file=source, field="path", value=relative
        )
    root = Path(root).resolve()
    target = (root / rel).resolve()
    if target != root and root not in target.parents:
        raise InputError("path would escape the output folder", file=source, field="path", value=relative)
    return target


def link_or_copy(src: str | Path, dst: str | Path, mode: str = "copy") -> None:
    """Place ``src`` at ``dst`` by ``copy`` (atomic), ``hardlink`` or ``symlink``; never touches src."""
    src, dst = Path(src), Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    if mode == "copy":
        atomic_copy(src, dst)
        return
    tmp = dst.with_name(f".{dst.name}.link.tmp")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    if mode == "hardlink":
        try:
            os.link(src, tmp)
        except OSError:  # across file systems a hard link is impossible: copy instead
            atomic_copy(src, dst)
            return
    elif mode == "symlink":
        os.symlink(src.resolve(), tmp)
    else:
        raise ValueError(f"mode must be one of 'copy', 'hardlink', 'symlink'. Got {mode!r} instead.")
    os.replace(tmp, dst)


MAX_COMPONENT_LENGTH = 200  # bytes in UTF-8; most file systems allow 255, and a suffix follows


def check_path_component(
    name: object, *, file: str | Path | None = None, field: str = "name"
) -> str:
    """Return ``name`` if it can be one file-name component; else raise :class:`InputError`.

    Strings from input files (a site's name, a class name) become parts of output file names.
    ``"/some/dir/notes"`` or ``"x/../../ESCAPED"`` would steer the write elsewhere, so a name
    must hold no path separator, be neither ``.`` nor ``..``, hold no NUL or control
    character and be at most ``MAX_COMPONENT_LENGTH`` bytes long.
    """
    if not isinstance(name, str):
        raise InputError("must be a string (quote it in YAML)", file=file, field=field, value=name)
    problem = None
    if not name.strip():
        problem = "must not be empty"
    elif "/" in name or "\\" in name:
        problem = "must not hold a path separator ('/' or '\\\\'): it becomes part of a file name"
    elif name in (".", ".."):
        problem = "must not be '.' or '..': it becomes part of a file name"
    elif any(ord(ch) < 32 or ord(ch) == 127 for ch in name):
        problem = "must not hold a NUL, newline or other control character"
    elif len(name.encode("utf-8")) > MAX_COMPONENT_LENGTH:
        problem = f"must be at most {MAX_COMPONENT_LENGTH} bytes long: it becomes part of a file name"
    if problem:
        raise InputError(problem, file=file, field=field, value=name)
    return name
