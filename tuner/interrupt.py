"""Ctrl-C that no library can swallow.

A solver may catch the ``KeyboardInterrupt`` raised inside its callbacks (CasADi/IPOPT does, and
then reports an ordinary failure). :func:`install` records every SIGINT before raising, and
:func:`check` raises it again where `tuner` regains control: each progress report and every file
write (:mod:`tuner.fileio`), so an interrupted run stops with exit status 130 and writes nothing.
"""
from __future__ import annotations

import signal
import threading

__all__ = ["install", "restore", "requested", "check"]

_state = {"requested": False}


def _handler(signum, frame):
    _state["requested"] = True
    raise KeyboardInterrupt


def install():
    """Install the recording handler for SIGINT and SIGTERM (main thread only: a ``kill`` stops a run as Ctrl-C
    does, removing a half-written file); return the previous ones for :func:`restore`."""
    _state["requested"] = False
    if threading.current_thread() is not threading.main_thread():
        return None
    return {sig: signal.signal(sig, _handler) for sig in (signal.SIGINT, signal.SIGTERM)}


def restore(previous) -> None:
    if previous is not None and threading.current_thread() is threading.main_thread():
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def requested() -> bool:
    return _state["requested"]


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a SIGINT arrived since :func:`install`, even one a library swallowed."""
    if _state["requested"]:
        raise KeyboardInterrupt
