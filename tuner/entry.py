"""The ``tuner`` command's entry point: a Ctrl-C while the command's libraries load is one line, not a traceback.

``import tuner`` loads no numerical library, so this module starts in milliseconds; everything :mod:`tuner.cli`
needs (numpy, the stages) is imported inside :func:`main`, and the parser is built there; a KeyboardInterrupt is
caught like one during the command itself (exit 130, nothing written: nothing has run yet).
"""
from __future__ import annotations

import sys

__all__ = ["main"]


def main() -> int:
    from . import interrupt  # signal and threading only: no numerical library yet
    previous = interrupt.install()
    try:
        from .cli import main as run
    except KeyboardInterrupt:   # while the libraries load
        return _interrupted(interrupt)
    except ImportError:         # a C extension's init turns a pending interrupt into "initialization failed"
        if interrupt.requested():
            return _interrupted(interrupt)
        raise
    finally:
        interrupt.restore(previous)
    try:
        return run()            # once the command runs, a Ctrl-C is its own to report (one line, exit 130)
    except KeyboardInterrupt:   # while the arguments are parsed, before the command's handler is in place
        return _interrupted(interrupt)


def _interrupted(interrupt) -> int:
    print(f"tuner: interrupted ({interrupt.how()}) while starting: nothing written", file=sys.stderr)
    return interrupt.exit_status()
