"""The worker processes of a comparison: a pool whose workers die with their parent, and the
progress bar."""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import suppress

__all__ = ["worker_pool"]

def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool whose workers die with this process, even when it is SIGKILLed (see
    :func:`_die_with_parent`)."""
    ctx = multiprocessing.get_context()
    # fork and spawn make the workers our children; forkserver's are the server's, which exits with us
    parent = os.getpid() if ctx.get_start_method() in ("fork", "spawn") else None
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_die_with_parent, initargs=(parent,))


def _die_with_parent(parent: int | None, interval: float = 0.5) -> None:
    """Worker initializer: ask Linux to SIGKILL this process when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``), falling back to a watchdog thread that polls ``os.getppid()``;
    exit at once when the parent is already gone (reparented before the request took hold)."""
    if parent is None:
        parent = os.getppid()
    try:
        if not sys.platform.startswith("linux"):
            raise OSError("prctl is Linux only")
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) != 0:  # 1 = PR_SET_PDEATHSIG
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    except (OSError, AttributeError):
        _start_watchdog(parent, interval)
    if os.getppid() != parent:
        os._exit(1)


def _start_watchdog(parent: int, interval: float) -> threading.Thread:
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(interval)
        os._exit(1)

    thread = threading.Thread(target=watch, name="die-with-parent", daemon=True)
    thread.start()
    return thread


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel the queued tasks and end the workers now (not after their running episodes)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # shutdown() forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with suppress(Exception):
            proc.terminate()


def _progress(total: int, enabled: bool) -> Callable[..., None]:
    if not enabled:
        return lambda n, close=False: None
    try:
        from tqdm import tqdm

        t = tqdm(total=total, desc="episodes", file=sys.stderr)

        def update(n: int, close: bool = False) -> None:
            t.update(n)
            if close:
                t.close()

        return update
    except ImportError:  # pragma: no cover
        done = [0]

        def update(n: int, close: bool = False) -> None:
            done[0] += n
            if n:
                print(f"episodes {done[0]}/{total}", file=sys.stderr)

        return update
