"""Ctrl-C that no library can swallow, and that never lands where Python cannot take it.

A solver may catch the ``KeyboardInterrupt`` raised inside its callbacks (CasADi/IPOPT does, and
then reports an ordinary failure). :func:`install` records every SIGINT before raising, and
:func:`check` raises it again where `tuner` regains control: each progress report and every file
write (:mod:`tuner.fileio`), so an interrupted run stops with exit status 130 and writes nothing.

Some places cannot take a ``KeyboardInterrupt``: an import (a C extension's initialisation turns it
into ``ImportError: initialization failed``, and one that runs code through the C API leaves the
interpreter to kill itself with SIGINT at exit, exit status -2 instead of 130), a finaliser or weakref
callback (Python prints "Exception ignored in ..."), a Dask cluster half started. There the handler
records the signal and raises it later: inside an import or a finaliser it is re-delivered every
:data:`RETRY_S` seconds until it lands outside; inside a :func:`held` block it is raised as the block
ends.
"""
from __future__ import annotations

import _thread
import contextlib
import os
import signal
import sys
import threading

__all__ = ["install", "restore", "requested", "check", "how", "exit_status", "held", "recorded", "RETRY_S"]

RETRY_S = 0.02
"""Seconds between re-deliveries of an interrupt that arrived inside an import or a finaliser."""

SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: importlib's own code: frozen (the default) or from its files (``python -X frozen_modules=off``)
_IMPORT_FILES = ("importlib._bootstrap>", "importlib._bootstrap_external>", os.path.join("importlib", "_bootstrap.py"),
                 os.path.join("importlib", "_bootstrap_external.py"))

_state: dict = {"requested": False, "signal": None, "held": 0, "arrived": 0, "retry": None, "deferred": False}


def _raise():
    _state["deferred"] = False          # raised: nothing left to re-deliver
    raise KeyboardInterrupt


def _handler(signum, frame):
    _state["requested"] = True
    _state["signal"] = signum
    _state["arrived"] += 1
    if _state["held"]:
        return                          # the held block raises it as it ends
    if _importing(frame):
        _later(signum)
        return
    _raise()


def _importing(frame) -> bool:
    """Whether ``frame`` runs inside an import (importlib's frames below it)."""
    while frame is not None:
        if frame.f_code.co_filename.endswith(_IMPORT_FILES):
            return True
        frame = frame.f_back
    return False


def _later(signum: int) -> None:
    """Ask the re-delivery thread to deliver ``signum`` again in :data:`RETRY_S` seconds (a write to a pipe: no lock
    the interrupted code might hold)."""
    _state["deferred"] = True
    w = _state["retry"]
    if w is not None:
        with contextlib.suppress(OSError):
            os.write(w, bytes([signum]))


def _redeliver(r: int) -> None:
    import time
    while True:
        got = os.read(r, 1)
        if not got:
            return
        time.sleep(RETRY_S)
        # a later install() began a new run, or the handler is gone: the old interrupt is not this run's
        if _state["deferred"] and signal.getsignal(got[0]) is _handler:
            _thread.interrupt_main(signal.Signals(got[0]))


def _start_redelivery() -> None:
    if _state["retry"] is None:
        r, w = os.pipe()
        os.set_blocking(w, False)
        threading.Thread(target=_redeliver, args=(r,), name="tuner-interrupt-redelivery", daemon=True).start()
        _state["retry"] = w


def _unraisable(hook):
    def unraisable(info):
        if info.exc_type is KeyboardInterrupt and _state["requested"]:
            _later(_state["signal"] or signal.SIGINT)      # raised in a finaliser: deliver it again outside
            return
        hook(info)
    return unraisable


def install():
    """Install the recording handler for SIGINT and SIGTERM (main thread only: a ``kill`` stops a run as Ctrl-C
    does, removing a half-written file); return the previous ones for :func:`restore`. Installed already (the entry
    point's, while the libraries load), it keeps what it recorded: an interrupt deferred until an import ended is
    still this run's."""
    if threading.current_thread() is not threading.main_thread():
        _state.update(requested=False, signal=None, deferred=False)
        return None
    if signal.getsignal(signal.SIGINT) is not _handler:
        _state.update(requested=False, signal=None, deferred=False)
    arrived = _state["arrived"]
    _state["held"] += 1                 # the redelivery thread's start waits on a lock: no interrupt inside
    try:
        previous = {sig: signal.signal(sig, _handler) for sig in SIGNALS}
        _start_redelivery()
        previous["unraisablehook"] = sys.unraisablehook
        sys.unraisablehook = _unraisable(sys.unraisablehook)
    finally:
        _state["held"] -= 1
    if _state["arrived"] != arrived and not _state["held"]:
        _raise()
    return previous


def restore(previous) -> None:
    """Put back what :func:`install` replaced; back outside any run, nothing is re-delivered and nothing recorded."""
    if previous is not None and threading.current_thread() is threading.main_thread():
        previous = dict(previous)
        sys.unraisablehook = previous.pop("unraisablehook")
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if signal.getsignal(signal.SIGINT) is not _handler:
            _state.update(requested=False, signal=None, deferred=False)


@contextlib.contextmanager
def recorded():
    """A block in which SIGINT and SIGTERM are only recorded, for :func:`check` to raise after it: code that a
    ``KeyboardInterrupt`` would reach only through a library's callbacks (IPOPT's iteration callback, which CasADi
    reports as a WARNING and swallows), and that stops itself when :func:`requested` turns true."""
    _state["held"] += 1
    try:
        yield
    finally:
        _state["held"] -= 1


@contextlib.contextmanager
def held():
    """A block no interrupt may break (a Dask cluster and its client starting): SIGINT and SIGTERM are recorded and
    raised as ``KeyboardInterrupt`` when the block ends. In the main thread they are also blocked, so the threads and
    processes started inside (Dask's workers) inherit a mask without them: a Ctrl-C at the terminal reaches the
    command, which closes them, not each of them. Outside the main thread the block is an ordinary one."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    arrived = _state["arrived"]
    ours = signal.getsignal(signal.SIGINT) is _handler      # a command's run; else the API's, with Python's handler
    _state["held"] += 1
    try:
        previous = {sig: signal.signal(sig, _handler) for sig in SIGNALS}    # the library's own default too
        try:
            mask = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
            try:
                yield
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)    # a pending signal is recorded here
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    finally:
        _state["held"] -= 1
        if not ours:            # no command's run to stop later: the KeyboardInterrupt below is the whole report
            _state.update(requested=False, signal=None, deferred=False)
    if _state["arrived"] != arrived and not _state["held"]:
        _raise()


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
        _raise()
