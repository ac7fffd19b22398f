"""Progress on stderr for the library's ``progress=`` keywords: a live line on a terminal, a plain line at most every
:data:`LOG_INTERVAL_S` seconds into a pipe or a log. Every call first checks for a Ctrl-C that a solver swallowed."""
from __future__ import annotations

import sys

__all__ = ["LOG_INTERVAL_S", "terminal_progress", "study_progress"]

#: into a pipe or a log, a progress line at most this often [s] (none in a shorter run)
LOG_INTERVAL_S = 10.0


def _log_line(state: dict):
    """``emit(text)``: when stderr is not a terminal, print ``text`` on its own line once ``LOG_INTERVAL_S`` has
    passed since the start or the last line (a heartbeat for logs: nothing in a short run)."""
    import time

    state.setdefault("t", time.monotonic())

    def emit(text: str, final: bool = False) -> None:
        now = time.monotonic()
        if final or now - state["t"] >= LOG_INTERVAL_S:
            if final and not state.get("printed"):
                return                    # a run that printed nothing ends quietly
            state["t"], state["printed"] = now, True
            print(text, file=sys.stderr, flush=True)
    return emit


def terminal_progress(label: str):
    """The one progress reporter: a callable for the library's ``progress=`` keywords.

    ``show(x)`` draws a bar for a fraction x in [0, 1] (simulate, Monte Carlo); ``show(i, n)`` prints
    "label i/n" (the tuning starts). On stderr: redrawn in place on a terminal; into a pipe or a log, one plain
    line at most every ``LOG_INTERVAL_S`` seconds (none in a shorter run). Every call first checks for a Ctrl-C
    that a solver swallowed (:func:`tuner.interrupt.check`).
    """
    from ..interrupt import check

    tty = sys.stderr.isatty()
    state: dict = {"last": -1}
    log = None if tty else _log_line(state)

    def show(x: float, n: int | None = None) -> None:
        check()
        if log is not None:
            if n is not None:
                log(f"{label} {x}" + (f"/{n}" if n else ""), final=bool(n) and x >= n)
            else:
                log(f"{label} {int(100 * x)}%", final=x >= 1)
            return
        if n is not None:           # a count; n = 0: open-ended (e.g. CMA-ES generations)
            print(f"\r{label} {x}" + (f"/{n}" if n else "") + "\x1b[K", end="" if (not n or x < n) else "\n",
                  file=sys.stderr, flush=True)        # (ESC [K: the rest of a longer line before is cleared)
            return
        pct = int(100 * x)
        if pct != state["last"]:
            state["last"] = pct
            bar = "#" * (pct // 4)
            print(f"\r{label} [{bar:<25}] {pct:3d}%", end="" if pct < 100 else "\n", file=sys.stderr, flush=True)
    return show


def study_progress(label: str = "tuner study"):
    """The progress reporter of ``tuner study`` (the pattern of :func:`terminal_progress`): points done of
    the total, failed and the rate, on one line of stderr redrawn on a terminal, a plain line at most every
    ``LOG_INTERVAL_S`` seconds into a pipe or a log."""
    from ..interrupt import check

    tty = sys.stderr.isatty()
    log = None if tty else _log_line({})

    def show(done: int, failed: int, total: int, rate: float) -> None:
        check()
        text = f"{label}: {done}/{total} points, {failed} failed, {rate:.3g} points/s"
        if log is not None:
            log(text, final=done >= total)
        else:
            print("\r" + text, end="" if done < total else "\n", file=sys.stderr, flush=True)
    return show
