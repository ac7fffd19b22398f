"""The ``tuner`` command's entry point: a Ctrl-C while the command's libraries load is one line, not a traceback.

``import tuner`` loads no numerical library, so this module starts in milliseconds; everything :mod:`tuner.cli`
needs (numpy, the stages) is imported inside :func:`main`, and the parser is built there, where a KeyboardInterrupt is
caught like one during the command itself (exit 130, nothing written: nothing has run yet).
"""
from __future__ import annotations

import sys

__all__ = ["main"]

EXIT_INTERRUPTED = 130


def main() -> int:
    try:
        from .cli import main as run
        return run()            # a Ctrl-C once the command runs is its own to report (one line, exit 130)
    except KeyboardInterrupt:   # while the libraries load or the arguments are parsed
        print("tuner: interrupted (Ctrl-C) while starting: nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
