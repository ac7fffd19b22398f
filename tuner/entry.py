"""The ``tuner`` command's entry point: a Ctrl-C while the command's libraries load is one line, not a traceback.

``import tuner`` loads no numerical library, so this module starts in milliseconds; everything :mod:`tuner.cli`
needs (numpy, the stages) is imported inside :func:`main`, and the parser is built there; a KeyboardInterrupt is
caught like one during the command itself (exit 130, nothing written: nothing has run yet).
"""
from __future__ import annotations

import sys

__all__ = ["main"]


def main() -> int:
    try:
        from . import interrupt  # signal and threading only: no numerical library yet
        interrupt.install()      # kept for the command: tuner.cli's own install() keeps what this one recorded
        try:
            from .cli import main as run
        except ImportError:      # a C extension's init turns a pending interrupt into "initialization failed"
            if not interrupt.requested():
                raise
        interrupt.check()        # an interrupt deferred until the libraries' imports ended
    except KeyboardInterrupt:    # Python's own handler, before tuner's is in place, or tuner's
        return _interrupted()
    try:
        return run()             # once the command runs, a Ctrl-C is its own to report (one line, exit 130)
    except KeyboardInterrupt:    # while the arguments are parsed, before the command's handler is in place
        return _interrupted()


def _interrupted() -> int:
    interrupt = sys.modules.get(f"{__package__}.interrupt")
    how, status = (interrupt.how(), interrupt.exit_status()) if interrupt is not None else ("Ctrl-C", 130)
    print(f"tuner: interrupted ({how}) while starting: nothing written", file=sys.stderr)
    return status
