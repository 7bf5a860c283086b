"""Where the harness's episodes run: this machine's process pool, or Ray (one machine or a cluster).

The episode task is the same pure function of (method, scenario, seed) on every backend, so
every backend gives the same per-step errors for the same seeds; only the wall-clock decision
times differ. Ray is optional (the ``distributed`` extra) and imported only when asked for.

- ``local`` (default): in this process (``workers=1``) or a process pool whose workers die with
  it (:func:`baselines.harness.worker_pool`).
- ``ray``: every episode a Ray task (``num_cpus=1``). Without ``address`` a local Ray is started
  for the run with ``workers`` CPUs and shut down after it; with ``address`` (``HOST:PORT`` or
  ``ray://HOST:PORT``, or ``auto``) the run joins that cluster, whose nodes must have this
  package installed (the same version: the tasks are pickled by reference). Ctrl-C or a failed
  task cancels the queued and running tasks before the error propagates.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

__all__ = ["BACKENDS", "check_backend", "ray_session", "ray_map"]

BACKENDS = ("local", "ray")
RAY_CONNECT_TIMEOUT_S = 15
"""How long joining ``--address`` may take before it counts as unreachable."""


_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"


def _reachable(address: str, timeout: float = 5.0) -> None:
    """``ValueError`` unless ``address`` (``HOST:PORT``: a head's GCS, or ``ray://HOST:PORT``: its
    client server) answers like a gRPC server within ``timeout`` s: a TCP connection, then an
    HTTP/2 SETTINGS frame in reply to the client preface. Ray itself retries a dead or wrong
    address for minutes; this refuses it at once."""
    import socket

    if address == "auto":
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"--address must be HOST:PORT, ray://HOST:PORT or auto, got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout) as conn:
            conn.settimeout(timeout)
            conn.sendall(_HTTP2_PREFACE)
            head = conn.recv(9)
    except OSError as exc:
        raise ValueError(f"cannot reach the Ray cluster at {address}: {exc}") from None
    if len(head) < 4 or head[3] != 0x04:
        raise ValueError(f"cannot reach the Ray cluster at {address}: something answers there, but not a Ray "
                         "(gRPC) endpoint")


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ValueError("--backend ray needs Ray, which is not installed: pip install -e '.[rl,distributed]' "
                         "(torch==2.13.0 first), or run make test-distributed, which builds .venv-ray") from None
    return ray


def check_backend(backend: Any, address: Any = None) -> str:
    """``backend`` if it is one of :data:`BACKENDS` and usable here (Ray importable for "ray"),
    else ``ValueError`` with one line saying what to do; ``address`` only with "ray"."""
    if backend not in BACKENDS:
        raise ValueError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if address is not None:
        if backend != "ray":
            raise ValueError("--address needs --backend ray")
        if not isinstance(address, str) or not address.strip():
            raise ValueError(f"--address must be HOST:PORT, ray://HOST:PORT or auto, got {address!r}")
    if backend == "ray":
        _ray()
        if address is not None:
            _reachable(address)
    return backend


@contextlib.contextmanager
def ray_session(address: str | None, num_cpus: int) -> Iterator[Any]:
    """Ray, initialised for the block: a local instance of ``num_cpus`` CPUs started here (and
    shut down after), or the cluster at ``address`` (left running; :func:`check_backend` has
    probed it). A failure to start or join is a ``ValueError``."""
    ray = _ray()
    if ray.is_initialized():
        yield ray
        return
    os.environ.setdefault("RAY_gcs_rpc_server_connect_timeout_s", str(RAY_CONNECT_TIMEOUT_S))
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    kwargs: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        if address is None:
            ray.init(num_cpus=num_cpus, **kwargs)
        else:
            ray.init(address=address, **kwargs)
    except Exception as exc:  # ConnectionError, RuntimeError, TimeoutError... by Ray version
        with contextlib.suppress(Exception):
            ray.shutdown()
        where = f"the Ray cluster at {address}" if address else "a local Ray"
        raise ValueError(f"cannot start or reach {where}: {' '.join(str(exc).split())[:300]}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def ray_map(ray: Any, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
    """``fn(task)`` for every task as Ray tasks, yielded as they finish (any order). On any
    exception in the caller or a task (Ctrl-C included), the unfinished tasks are cancelled."""
    remote = ray.remote(num_cpus=1, max_retries=0)(fn)
    pending = [remote.remote(t) for t in tasks]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        for ref in pending:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
