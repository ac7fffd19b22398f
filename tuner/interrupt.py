"""Ctrl-C that no library can swallow.

A solver may catch the ``KeyboardInterrupt`` raised inside its callbacks (CasADi/IPOPT does, and
then reports an ordinary failure). :func:`install` records every SIGINT before raising, and
:func:`check` raises it again where `tuner` regains control: each progress report and every file
write (:mod:`tuner.fileio`), so an interrupted run stops with exit status 130 and writes nothing.
"""
from __future__ import annotations

import signal
import threading

__all__ = ["install", "restore", "requested", "check", "how", "exit_status"]

_state: dict = {"requested": False, "signal": None}


def _handler(signum, frame):
    _state["requested"] = True
    _state["signal"] = signum
    raise KeyboardInterrupt


def install():
    """Install the recording handler for SIGINT and SIGTERM (main thread only: a ``kill`` stops a run as Ctrl-C
    does, removing a half-written file); return the previous ones for :func:`restore`."""
    _state["requested"] = False
    _state["signal"] = None
    if threading.current_thread() is not threading.main_thread():
        return None
    return {sig: signal.signal(sig, _handler) for sig in (signal.SIGINT, signal.SIGTERM)}


def restore(previous) -> None:
    if previous is not None and threading.current_thread() is threading.main_thread():
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def requested() -> bool:
    return _state["requested"]


def how() -> str:
    """How the run was stopped, for its one line: ``Ctrl-C`` or ``SIGTERM``."""
    return "SIGTERM" if _state["signal"] == signal.SIGTERM else "Ctrl-C"


def exit_status() -> int:
    """The shell's convention, 128 + the signal's number: 130 for Ctrl-C (also when no handler saw it), 143 for a
    kill."""
    return 128 + int(_state["signal"] or signal.SIGINT)


def check() -> None:
    """Raise ``KeyboardInterrupt`` if a SIGINT arrived since :func:`install`, even one a library swallowed."""
    if _state["requested"]:
        raise KeyboardInterrupt
