"""Safe file output: atomic writes and paths that cannot escape an output folder.

Folder outputs (built beside OUT, renamed in, with a manifest) are in :mod:`workbench.core.output_folders`.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path, PurePosixPath
from typing import IO, Any

from workbench.core.errors import InputError
from workbench.core.images import check_is_image


def require_parent_folder(path: str | Path, *, field: str | None = None) -> None:
    """Refuse a file output whose folder does not exist (a typo in ``--json /data/reprots/x.json``
    should not create ``/data/reprots``): one line naming the path and the missing folder."""
    parent = Path(os.path.abspath(path)).parent
    if not parent.is_dir():
        what = "is not a folder" if parent.exists() else "does not exist"
        raise InputError(f"the folder {parent} {what}; create it first or choose another path", file=path,
                         field=field, show_value=False)


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", encoding: str | None = "utf-8", *,
                make_parents: bool = True) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on success it replaces ``path`` in one step.

    An interrupted run leaves the old file (or none), never a half-written one. There is no fsync:
    it made copying 10,000 small images take 48 s instead of 5 s, and it guards against a power cut,
    not against an interrupted run. ``make_parents=False`` (a file the user named on the command
    line) refuses a missing folder instead of creating it (:func:`require_parent_folder`).

    What is not a regular file is never replaced by the rename: a character device (``/dev/null``),
    a FIFO or a descriptor's link (``/dev/stdout``) is written through; a symbolic link to a file is
    followed, and its target replaced; a folder, a socket or a block device is refused in one line.
    """
    path = Path(path)
    kind = output_kind(path)
    if kind == "stream":
        with _open_through(path, mode, encoding) as fh:
            yield fh
        return
    if kind in ("folder", "other"):
        _refuse_kind(path, kind)
    if path.is_symlink():  # keep the link: the file it leads to is the output
        path = Path(os.path.realpath(path))
    if make_parents:
        path.parent.mkdir(parents=True, exist_ok=True)
    else:
        require_parent_folder(path)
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


# a link that names an open descriptor: /dev/stdout -> /proc/self/fd/1, /dev/fd/2
_FD_LINK = re.compile(r"^/(?:proc/(?P<pid>[^/]+)|dev)/fd/(?P<fd>\d+)$")


def _descriptor_link(path: Path) -> tuple[bool, int | None]:
    """Whether ``path`` is, or leads by links to, a descriptor's link (``/proc/self/fd/1``), and the
    descriptor when it is one of this process's own. The file behind such a link, a regular one
    included, belongs to whoever opened the descriptor: it is written through, never replaced."""
    current = os.path.abspath(path)
    for _ in range(40):  # the kernel's own limit on a chain of links
        found = _FD_LINK.match(current)
        if found:
            own = found["pid"] in (None, "self", "thread-self", str(os.getpid()))
            return True, int(found["fd"]) if own else None
        if not os.path.islink(current):
            return False, None
        target = os.readlink(current)
        current = os.path.normpath(os.path.join(os.path.dirname(current), target))
    return False, None


def output_kind(path: str | Path) -> str:
    """What ``path`` is as an output: ``"new"`` (nothing there, or a link to nothing), ``"file"`` (a
    regular file, through links), ``"stream"`` (a character device, a FIFO or a descriptor's link:
    written through), ``"folder"`` or ``"other"`` (a socket, a block device: refused)."""
    path = Path(path)
    if _descriptor_link(path)[0]:  # open or closed: never a temporary file in /proc/self/fd
        return "stream"
    try:
        st = os.stat(path)
    except OSError:  # nothing there; or a name too long, a loop of links: the write will say so
        return "new"
    if stat.S_ISDIR(st.st_mode):
        return "folder"
    if stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode):
        return "stream"
    return "file" if stat.S_ISREG(st.st_mode) else "other"


def _refuse_kind(path: Path, kind: str, field: str | None = None) -> None:
    what = ("output must be a file; it is an existing folder" if kind == "folder" else
            "output is not a regular file, a character device or a FIFO (a socket or a block device); "
            "choose a file")
    raise InputError(what, file=path, field=field, show_value=False)


@contextlib.contextmanager
def _open_through(path: Path, mode: str, encoding: str | None) -> Iterator[IO[Any]]:
    """Write into a device, a FIFO or a descriptor's link as it is: no temporary file, no rename.

    This process's own descriptor (``/dev/stdout``) is written through a copy of it, so that what
    the command prints there stays in order with it; a FIFO nobody reads would block the command for
    ever, so it is refused in one line instead."""
    import errno
    import sys

    is_link, own = _descriptor_link(path)
    if own is not None:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                if stream.fileno() == own:
                    stream.flush()
        try:
            fd = os.dup(own)
        except OSError as exc:  # the descriptor is closed
            raise InputError(f"output cannot be opened for writing ({exc.strerror})", file=path,
                             show_value=False) from None
    else:
        try:
            fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK | (os.O_APPEND if is_link else 0))
        except OSError as exc:
            if exc.errno == errno.ENXIO:
                raise InputError("output is a FIFO that no process reads; start its reader first or choose "
                                 "a file", file=path, show_value=False) from None
            raise InputError(f"output cannot be opened for writing ({exc.strerror})", file=path,
                             show_value=False) from None
        os.set_blocking(fd, True)
    binary = "b" in mode
    with os.fdopen(fd, mode, encoding=None if binary else encoding) as fh:
        yield fh


def check_output_file(path: str | Path | None, *, overwrite: bool, field: str | None = None,
                      flag: str = "--overwrite", stdout: bool = False) -> None:
    """Refuse, before any work, a file output that would replace what it should not.

    An existing regular file (a link to one included) is replaced only with ``overwrite``; a folder,
    a socket or a block device is refused; a character device (``/dev/null``), a FIFO or
    ``/dev/stdout`` is written through (:func:`atomic_open`). ``-`` means standard output where the
    command prints there (``stdout=True``) and is refused elsewhere. A missing folder is left to the
    writer (each command keeps its own rule). ``field`` is the option as the user wrote it.
    """
    if path is None:
        return
    if str(path) == "-":
        if stdout:
            return
        raise InputError("'-' (standard output) is not an output of this option; name a file (./- for a "
                         "file named '-')", file="-", field=field, show_value=False)
    path = Path(path)
    kind = output_kind(path)
    if kind in ("folder", "other"):
        _refuse_kind(path, kind, field)
    if kind == "file" and not overwrite:
        raise InputError(f"output file exists; pass {flag} to replace it, or choose another path", file=path,
                         field=field, show_value=False)


def beside(path: str | Path, suffix: str) -> Path | None:
    """The default output beside the output ``path`` (its plot: ``cam.yaml`` -> ``cam.png``), or None
    when ``path`` is a device, a FIFO or ``-``: ``/dev/null.png`` is nobody's file."""
    if str(path) == "-" or output_kind(path) == "stream":
        return None
    return Path(path).with_suffix(suffix)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str, *, make_parents: bool = True) -> None:
    with atomic_open(path, "w", make_parents=make_parents) as fh:
        fh.write(text)


def atomic_write_bytes(path: str | Path, data: bytes, *, make_parents: bool = True) -> None:
    with atomic_open(path, "wb", make_parents=make_parents) as fh:
        fh.write(data)


def json_safe(value: Any, *, nonfinite: str = "null", max_array: int | None = None,
              other: Callable[[Any], Any] | None = None) -> Any:
    """``value`` as strict JSON takes it: string keys, lists, plain numbers (numpy's included).

    NaN and the infinities have no JSON form: ``nonfinite="null"`` writes them as ``null`` (a metric
    that could not be computed), ``"text"`` as ``"nan"``/``"inf"`` (a value a finding reports, which
    the reader must see as it was). Arrays longer than ``max_array`` are summarised by shape and dtype.
    ``other`` turns any other object (an enum, a callable) into JSON; by default it is kept as is.
    """
    if nonfinite not in ("null", "text"):
        raise ValueError(f"nonfinite must be 'null' or 'text'. Got {nonfinite!r} instead.")
    return _json_safe(value, nonfinite, max_array, other)


def _json_safe(v: Any, nonfinite: str, max_array: int | None, other: Callable[[Any], Any] | None) -> Any:
    if isinstance(v, dict):
        return {str(k): _json_safe(x, nonfinite, max_array, other) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_safe(x, nonfinite, max_array, other) for x in v]
    if hasattr(v, "dtype") and hasattr(v, "tolist"):  # numpy, without importing it for plain data
        if getattr(v, "ndim", 0) and max_array is not None and v.size > max_array:
            return {"array_shape": list(v.shape), "dtype": str(v.dtype)}
        return _json_safe(v.tolist(), nonfinite, max_array, other)
    if isinstance(v, float) and not math.isfinite(v):
        return None if nonfinite == "null" else str(v)
    if v is None or isinstance(v, bool | int | float | str) or other is None:
        return v
    return other(v)


def atomic_write_json(path: str | Path, obj: Any, *, make_parents: bool = True) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, ensure_ascii=False, allow_nan=False) + "\n",
                      make_parents=make_parents)


def atomic_copy(src: str | Path, dst: str | Path) -> None:
    with open(src, "rb") as fin, atomic_open(dst, "wb") as fout:
        shutil.copyfileobj(fin, fout)


def escapes_lexically(relative: str) -> bool:
    """True for a path that leaves its folder by its text alone: absolute, a drive, or ``..``."""
    rel = PurePosixPath(relative.replace("\\", "/"))
    return rel.is_absolute() or bool(rel.parts and rel.parts[0].endswith(":")) or ".." in rel.parts


def safe_join(root: str | Path, relative: str, *, source: str | Path | None = None) -> Path:
    """``root / relative``, refusing any path that would land outside ``root``.

    ``relative`` comes from untrusted annotation files (``../../x.jpg``, ``/etc/passwd``,
    ``C:\\x``); such a path raises :class:`InputError` naming the file it came from.
    """
    if escapes_lexically(relative):
        raise InputError(
            "path would escape the output folder", file=source, field="path", value=relative
        )
    root = Path(root).resolve()
    target = (root / PurePosixPath(relative.replace("\\", "/"))).resolve()
    if target != root and root not in target.parents:
        raise InputError("path would escape the output folder", file=source, field="path", value=relative)
    return target


# the hidden build folder of an output_folder() run into OUT: .OUT.lwb-build-XXXX (output_folders.py)
_BUILD_TAG = ".lwb-build-"


def published_path(path: str | Path) -> Path:
    """Where ``path`` will lie once the build folder of
    :func:`~workbench.core.output_folders.output_folder` holding it is renamed in.

    A writer that records an absolute path of its own output (VOC's ``<path>``, a symlink between
    two output files) records this one, not the hidden build folder's.
    """
    parts = list(Path(os.path.abspath(path)).parts)
    for i, part in enumerate(parts):
        if part.startswith(".") and _BUILD_TAG in part:
            parts[i] = part[1:].rsplit(_BUILD_TAG, 1)[0]
    return Path(*parts)


def link_or_copy(src: str | Path, dst: str | Path, mode: str = "copy") -> None:
    """Place the image ``src`` at ``dst`` by ``copy`` (atomic), ``hardlink`` or ``symlink``; never
    touches src. A file that is not an image by its content is refused."""
    src, dst = Path(src), Path(dst)
    check_is_image(src)  # /etc/passwd behind a link named x.jpg never reaches an output
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.is_symlink():  # a link left in OUT may lead to the source: replace it, never write through it
        dst.unlink()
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
        os.symlink(published_path(src.resolve()), tmp)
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


@contextlib.contextmanager
def enospc_names(target: str | Path) -> Iterator[None]:
    """Turn "no space left on device" into one line naming what was being written."""
    import errno

    try:
        yield
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
        where = exc.filename or target
        raise InputError(f"no space left on device while writing {where}; nothing was left half-written",
                         file=target, show_value=False) from None


# ---- one rule for every command: no output may be an input, or lie inside an input folder ---------


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def refuse_overwriting_inputs(inputs: dict[str, list[Path]], outputs: dict[str, Path]) -> None:
    """Raise :class:`InputError` when an output is an input or lies inside an input folder.

    ``inputs`` maps an argument name to the paths it names (files, or folders whose whole tree is
    input: a dataset, an image folder); ``outputs`` maps an argument name to the path it writes.
    Called before any work starts. Two outputs that are the same path are refused too.
    """
    seen: dict[Path, str] = {}
    for oname, opath in outputs.items():
        real = Path(os.path.realpath(opath))
        if output_kind(opath) == "stream":  # /dev/null for two outputs, or a FIFO: nothing is replaced
            continue
        if real in seen:
            raise InputError(f"output is also the output of {seen[real]}", file=opath, field=oname,
                             show_value=False)
        seen[real] = oname
        for iname, paths in inputs.items():
            for ipath in paths:
                ireal = Path(os.path.realpath(ipath))
                if real == ireal or _same_file(opath, ipath):
                    raise InputError(f"output is the input {iname} (inputs are never modified)",
                                     file=opath, field=oname, value=str(ipath))
                if ipath.is_dir() and ireal in real.parents:
                    raise InputError(f"output lies inside the input folder {iname} (inputs are never "
                                     "modified)", file=opath, field=oname, value=str(ipath))
                if real.is_dir() and real in ireal.parents and ipath.exists():
                    raise InputError(f"output folder holds the input {iname} (inputs are never modified)",
                                     file=opath, field=oname, value=str(ipath))
