"""The engine ``vcs campaign`` and ``vcs evaluate`` run their tasks on: Dask.

:class:`Engine` hides the three ways a batch of tasks runs:

- a :class:`dask.distributed.LocalCluster` (the default): one worker process
  per core, each single-threaded (Drake and the sensor are single-threaded;
  one process per core keeps them from sharing an interpreter lock). Where the
  platform has it, the workers are forked from a server process that imported the
  warm-up modules once (``forkserver`` with them preloaded): a worker starts with
  pydrake and the testbed imported instead of importing them itself;
- any running Dask scheduler (``scheduler="tcp://host:8786"``): the workers
  need only the project installed (``pip install vcs-fmu``); tasks are plain
  functions of plain values, results come back to this process, which alone
  writes files;
- in-process, one task after the other (``serial=True``; also ``workers=1``
  without a scheduler): for tests, ``--case K`` and debugging.

Tasks are submitted with a key and a priority (higher first). :meth:`Engine.completed`
yields ``(key, result)`` as tasks finish, in whatever order; more tasks may
be submitted while iterating. A task whose worker died is run again on
another worker by Dask itself (up to ``distributed.scheduler.allowed-failures``
times); after that, or if the task raised, the yielded result is the
exception (an instance of :class:`BaseException`), never a lost batch.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import os
import sys
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from typing import Any

__all__ = ["Engine", "default_workers", "log", "tls_security"]


def _import_modules(names: list[str]) -> float:
    """Import ``names`` in this (worker) process; returns the wall time it took, s."""
    import importlib
    import time

    t0 = time.perf_counter()
    for name in names:
        importlib.import_module(name)
    return time.perf_counter() - t0


def _worker_start_method(warm_up: Sequence[str]) -> str:
    """How a local cluster starts its worker processes: ``forkserver`` with the
    ``warm_up`` modules preloaded where the platform has it (the server imports them once,
    each worker is forked with them), else ``spawn``. The preload takes effect when this
    process's fork server starts (its first worker); later clusters share that server."""
    import multiprocessing

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return "spawn"
    multiprocessing.set_forkserver_preload(list(warm_up))
    return "forkserver"


def log(msg: str) -> None:
    """One progress line on stderr."""
    print(msg, file=sys.stderr, flush=True)


def default_workers() -> int:
    """Worker processes of a local cluster: one per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                 # not on Linux
        return max(1, os.cpu_count() or 1)


def tls_security(tls: bool = False, ca_file: str | None = None, cert: str | None = None,
                 key: str | None = None):
    """The ``security`` of an :class:`Engine` from command-line options.

    ``tls``: temporary certificates for a local cluster (True). ``ca_file``, ``cert``,
    ``key``: a ``distributed.security.Security`` for a ``tls://`` scheduler, encryption
    required. None of them: None (Dask's configuration decides).
    """
    files = {"ca_file": ca_file, "cert": cert, "key": key}
    if tls and any(files.values()):
        raise ValueError("--tls makes temporary certificates for a local cluster; "
                         "--tls-ca-file/--tls-cert/--tls-key are for a running scheduler")
    if tls:
        return True
    if not any(files.values()):
        return None
    for name, path in files.items():
        if path is not None and not os.path.isfile(path):
            raise ValueError(f"--tls-{name.replace('_', '-')}: {path!r} not found")
    if ca_file is None or cert is None:
        raise ValueError("TLS to a scheduler needs --tls-ca-file and --tls-cert "
                         "(and --tls-key unless the key is in the certificate file)")
    from distributed.security import Security

    return Security(tls_ca_file=ca_file, tls_client_cert=cert, tls_client_key=key,
                    require_encryption=True)


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Fail at once, with the reason, when nothing answers at a scheduler's address
    (Dask's own client retries for its whole timeout)."""
    import socket
    from urllib.parse import urlsplit

    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if parts.scheme not in ("tcp", "tls") or not host or not port:
        raise ValueError(f"--scheduler: {address!r} is not a scheduler address "
                         f"(tcp://HOST:PORT or tls://HOST:PORT)")
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ValueError(f"--scheduler: cannot reach {address}: "
                         f"{exc.strerror or exc} (is the scheduler running?)") from None


class Engine:
    """A batch of keyed tasks on Dask (or in this process).

    Parameters
    ----------
    workers : int, optional
        Worker processes of the local cluster (default: one per core). 1
        without ``scheduler`` runs in this process.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); no local
        cluster is started.
    serial : bool
        Run every task in this process, in priority order (no Dask).
    security : distributed.security.Security or True, optional
        TLS for the scheduler, the workers and this client. ``True``: a local cluster
        with temporary certificates that only this process holds
        (``Security.temporary()``). A ``Security`` of your certificates for a running
        ``tls://`` scheduler. None: Dask's configuration (``distributed.comm.tls``).
    dashboard_address : str
        Where a local cluster serves the Dask dashboard: this machine only unless
        told (``":8787"`` serves every interface).
    warm_up : sequence of str
        Modules every worker imports at the start, all workers at once, before any
        task runs (the tasks' first import of pydrake and the testbed: seconds per
        process). :attr:`warm_up_s` holds each worker's time for it. A worker that
        cannot import them is an error at the start.

    Use as a context manager: the cluster starts on entry and stops on exit (or, after
    :meth:`close` with ``wait=False``, in the background until :meth:`wait_closed`). A
    local cluster listens on 127.0.0.1 only: nobody else on the network reaches its
    scheduler, workers or dashboard.
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None,
                 serial: bool = False, security=None,
                 dashboard_address: str = "127.0.0.1:0", warm_up: Sequence[str] = ()):
        if workers is not None and workers < 1:
            raise ValueError(f"--workers: must be at least 1, got {workers}")
        self.workers = workers or default_workers()
        self.scheduler = scheduler
        self.serial = serial or (scheduler is None and self.workers == 1)
        self.security = security
        self.dashboard_address = dashboard_address
        self.client = None
        self.cluster = None
        self._seq = itertools.count()
        self._queue: list[tuple[int, int, str, Callable, tuple]] = []
        self._futures: dict[Any, str] = {}
        self._ac = None
        self.warm_up = tuple(warm_up)
        self.warm_up_s: dict[str, float] = {}
        self._closing: threading.Thread | None = None
        # Dask keys are shared by every client of a scheduler: ours carry a token.
        self._token = uuid.uuid4().hex[:8]

    # -- lifetime ------------------------------------------------------------------
    def __enter__(self) -> Engine:
        if self.serial:
            return self
        from dask.distributed import Client, LocalCluster

        if self.scheduler is not None:
            _check_reachable(self.scheduler)
            security = None if self.security is True else self.security
            try:
                self.client = Client(self.scheduler, timeout="20s", security=security)
            except (OSError, TimeoutError) as exc:
                raise ValueError(f"--scheduler: cannot reach {self.scheduler}: "
                                 f"{' '.join(str(exc).split())}") from None
        else:
            import dask

            protocol = "tls://" if self.security is not None else "tcp://"
            method = _worker_start_method(self.warm_up)
            with dask.config.set({"distributed.worker.multiprocessing-method": method}):
                self.cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                            processes=True, host=f"{protocol}127.0.0.1",
                                            dashboard_address=self.dashboard_address,
                                            security=self.security,
                                            silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        if self.warm_up:
            try:
                self.warm_up_s = self.client.run(_import_modules, list(self.warm_up))
            except Exception as exc:
                self.close()
                raise RuntimeError(f"the Dask workers cannot import {', '.join(self.warm_up)}"
                                   f": {type(exc).__name__}: {exc} (is the project installed "
                                   f"where they run?)") from None
        return self

    def __exit__(self, *exc) -> None:
        if self._closing is None:
            self.close()

    def close(self, wait: bool = True) -> None:
        """Cancel what is left and stop the cluster (if this engine started it).

        ``wait=False``: stop it in a background thread (the workers' processes take a
        second or two to end) while this process goes on; :meth:`wait_closed` waits."""
        if not wait and not self.serial and self._closing is None:
            self._closing = threading.Thread(target=self._close, name="engine-close",
                                             daemon=True)
            self._closing.start()
            return
        self.wait_closed()
        self._close()

    def wait_closed(self) -> None:
        """Wait for a :meth:`close` with ``wait=False`` to finish."""
        if self._closing is not None:
            self._closing.join()

    def _close(self) -> None:
        if self.client is not None:
            try:
                if self._futures:
                    self.client.cancel(list(self._futures))
            finally:
                self.client.close()
                self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None
        self._futures.clear()

    # -- what the user sees ----------------------------------------------------------
    @property
    def dashboard_link(self) -> str | None:
        """The Dask dashboard's address (None in-process or without bokeh)."""
        if self.client is None:
            return None
        try:
            return self.client.dashboard_link
        except Exception:                  # no dashboard served (bokeh missing)
            return None

    def describe(self) -> str:
        """Where the tasks run, in words."""
        if self.serial:
            return "in this process"
        if self.scheduler is not None:
            n = len(self.client.scheduler_info().get("workers", {}))
            return f"on the scheduler {self.scheduler} ({n} workers now)"
        return f"on a local cluster of {self.workers} single-threaded worker processes"

    def running(self) -> int:
        """Tasks being processed by a worker now."""
        if self.client is None:
            return 0
        try:
            threads = self.client.nthreads()
            return sum(min(len(v), threads.get(w, 1))
                       for w, v in self.client.processing().items())
        except Exception:
            return 0

    def pending(self) -> int:
        """Tasks submitted and not yet yielded."""
        return len(self._queue) + len(self._futures)

    def worker_pids(self) -> dict[str, int]:
        """Process id of each worker (address -> pid)."""
        if self.client is None:
            return {}
        return self.client.run(os.getpid)

    # -- tasks -----------------------------------------------------------------------
    def submit(self, key: str, fn: Callable, *args: Any, priority: int = 0) -> None:
        """Queue ``fn(*args)`` under ``key`` (unique in the batch); higher priority first."""
        if self.serial:
            heapq.heappush(self._queue, (-priority, next(self._seq), key, fn, args))
            return
        from dask.distributed import as_completed

        # pure=False: a key is a name, not a cache; retries are Dask's own (lost workers).
        fut = self.client.submit(fn, *args, key=f"{key}-{self._token}", pure=False,
                                 priority=priority)
        self._futures[fut] = key
        if self._ac is None:
            self._ac = as_completed([fut])
        else:
            self._ac.add(fut)

    def completed(self) -> Iterator[tuple[str, Any]]:
        """``(key, result)`` of each task as it finishes (result: the exception if it failed)."""
        if self.serial:
            while self._queue:
                _, _, key, fn, args = heapq.heappop(self._queue)
                try:
                    result = fn(*args)
                except Exception as exc:       # noqa: BLE001 (reported to the caller)
                    result = exc
                yield key, result
            return
        while self._futures:
            fut = next(self._ac)
            key = self._futures.pop(fut)
            try:
                result = fut.result()
            except Exception as exc:           # raised in the task, or KilledWorker
                result = exc
            fut.release()
            yield key, result
        self._ac = None
