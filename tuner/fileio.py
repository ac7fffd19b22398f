"""Atomic file writes: a temporary file in the target directory, then a rename.

A failed or interrupted write leaves no partial file behind; a missing directory, an
existing file (without ``force``) or an unwritable path raise one-line input errors.
"""
from __future__ import annotations

from pathlib import Path

from .errors import TunerInputError

__all__ = ["atomic_write_text"]


def atomic_write_text(path: str | Path, text: str, *, force: bool = True, option: str = "--out") -> Path:
    target = Path(path)
    key = option.lstrip("-")
    if not target.parent.exists():
        raise TunerInputError(option, key, "must be in an existing directory", str(target.parent))
    if target.exists() and not force:
        raise TunerInputError(option, key, "already exists (use --force to replace it)", str(target))
    tmp = target.with_name(f".{target.name}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise TunerInputError(option, key, f"must be writable ({exc.strerror})", str(target)) from None
    return target
