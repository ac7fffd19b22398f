"""Preloaded into every worker of the local cluster (``distributed.worker.preload``): a Ctrl-C is the parent's.

A Ctrl-C at a terminal goes to every process of the foreground group, the local cluster's workers too; each
printed its own KeyboardInterrupt traceback (60–90 lines after tuner's one line). The parent takes the
interrupt and closes the cluster, which ends its workers; so a worker ignores SIGINT from its set-up on.
"""
from __future__ import annotations

import signal


def dask_setup(worker) -> None:  # noqa: ARG001 - Dask's preload hook
    signal.signal(signal.SIGINT, signal.SIG_IGN)
