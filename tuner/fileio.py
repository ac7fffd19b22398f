"""The one way `tuner` writes a file: checked, then atomic (unique temporary file, fsync, rename).

Rules (the same for ``--out``, ``--export``, ``--plot`` and every gains or controller file):

- the parent must be an existing directory;
- a path that exists is replaced only with ``force``, only when it is a regular file (never a
  device node, a FIFO, a socket, a directory or a symbolic link), and never when it is one of the
  command's own inputs (compared by device and inode, so hard links count too);
- the text goes to a unique temporary file in the target directory (``tempfile.mkstemp``), is
  flushed to disk (``fsync``) and renamed over the target (``os.replace``); any failure (an
  unwritable directory, a full disk, an interrupt) removes the temporary file and leaves the
  target as it was.

Every refusal is a :class:`~tuner.errors.TunerInputError` (one line; exit status 2 in the CLI).
"""
from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

from .errors import TunerInputError

__all__ = ["check_target", "atomic_write_bytes", "atomic_write_text"]


def _same_file(a: Path, b: str | Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_target(path: str | Path, *, force: bool, option: str = "--out",
                 inputs: Iterable[str | Path | None] = ()) -> Path:
    """Refuse ``path`` as an output unless the rules of this module allow writing it (nothing is written)."""
    target = Path(path)
    key = option.lstrip("-")
    last = str(path).replace(os.sep, "/").rsplit("/", 1)[-1]      # as written: pathlib drops a trailing "/."
    if not str(path) or target.name in ("", ".", "..") or last in ("", ".", ".."):
        raise TunerInputError(option, key, "must name a file (not empty, not a directory)", str(path))
    parent = target.parent
    if not parent.is_dir():
        rule = "must be in an existing directory" if not os.path.lexists(parent) else \
            "must be in a directory (its parent is not a directory)"
        raise TunerInputError(option, key, rule, str(parent))
    for inp in inputs:
        if inp is not None and _same_file(target, inp):
            raise TunerInputError(option, key, f"must not be one of the command's inputs (it is {inp})", str(path))
    try:
        st = os.lstat(target)
    except FileNotFoundError:
        return target
    except OSError as exc:
        raise TunerInputError(option, key, f"must be accessible ({exc.strerror})", str(path)) from None
    if stat.S_ISLNK(st.st_mode):
        raise TunerInputError(option, key, "must not be a symbolic link (only regular files are replaced)", str(path))
    if not stat.S_ISREG(st.st_mode):
        kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a device" if stat.S_ISCHR(st.st_mode)
                or stat.S_ISBLK(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode) else "not a regular file")
        raise TunerInputError(option, key, f"must be a regular file or a new path (it is {kind})", str(path))
    if not force:
        raise TunerInputError(option, key, "already exists (use --force to replace it)", str(path))
    return target


def atomic_write_bytes(path: str | Path, data: bytes, *, force: bool = False, option: str = "--out",
                       inputs: Iterable[str | Path | None] = ()) -> Path:
    """Write ``data`` to ``path`` atomically under the rules of this module; return the path."""
    from .interrupt import check

    check()                     # after a Ctrl-C (even one a solver swallowed) nothing is written
    inputs = tuple(inputs)
    target = check_target(path, force=force, option=option, inputs=inputs)
    key = option.lstrip("-")
    tmp = None
    remove_stale_temporaries(target)
    try:
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp")
        try:
            umask = os.umask(0)
            os.umask(umask)
            os.fchmod(fd, 0o666 & ~umask)
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        check_target(path, force=force, option=option, inputs=inputs)   # nothing changed meanwhile
        check()
        os.replace(tmp, target)
        tmp = None
        try:
            dfd = os.open(target.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError:
            pass            # a directory that cannot be fsynced: the rename itself is done
    except OSError as exc:
        raise TunerInputError(option, key, f"must be writable ({exc.strerror or exc})", str(path)) from None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
    return target


def remove_stale_temporaries(target: Path) -> list[Path]:
    """Remove the temporaries a killed writer left beside ``target`` (``.NAME.<pid>.<random>.tmp``, written by
    :func:`atomic_write_bytes`) whose process no longer runs; a live writer's are kept. Returns what it removed.

    A SIGKILL cannot be caught, so the one place to clean up is the next write of the same path."""
    prefix = f".{target.name}."
    removed: list[Path] = []
    try:
        names = os.listdir(target.parent)
    except OSError:
        return removed
    for name in names:
        if not (name.startswith(prefix) and name.endswith(".tmp")):
            continue
        pid_text = name[len(prefix):].split(".", 1)[0]
        if not pid_text.isdigit() or int(pid_text) == os.getpid():
            continue
        try:
            os.kill(int(pid_text), 0)
            continue                    # the writer still runs
        except ProcessLookupError:
            pass
        except (PermissionError, OverflowError, OSError):
            continue                    # another user's process, or not a pid: leave it
        p = target.parent / name
        try:
            if p.is_file() and not p.is_symlink():
                p.unlink()
                removed.append(p)
        except OSError:
            pass
    return removed


def atomic_write_text(path: str | Path, text: str, *, force: bool = False, option: str = "--out",
                      inputs: Iterable[str | Path | None] = ()) -> Path:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"), force=force, option=option, inputs=inputs)
