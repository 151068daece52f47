"""Dask clients of a sweep: the local cluster (started without re-running ``__main__``)
or an existing scheduler. A local cluster listens on 127.0.0.1 only and has no dashboard
unless one is asked for."""

from __future__ import annotations

import contextlib
import importlib.machinery
import logging
import os
import sys
from collections.abc import Iterator
from typing import Any

from .errors import SweepError
from .run import one_line

__all__ = ["local_client", "open_client", "dashboard_address"]


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def _main_not_reimported() -> Iterator[None]:
    """Spawn worker processes without re-running a plain script's top-level code.

    ``multiprocessing`` (spawn/forkserver) makes each child import the parent's main *file*
    as ``__mp_main__``, so an unguarded script (or a notebook exported to ``.py``) that
    calls :func:`run_sweep` would run again in every worker. A main module whose spec is
    named ``__main__`` is not re-imported; the sweep tasks are library functions and never
    need the main module, so this is safe. Restored on exit.
    """
    main = sys.modules.get("__main__")
    if main is None or getattr(main, "__spec__", None) is not None \
            or getattr(main, "__file__", None) is None:
        yield
        return
    main.__spec__ = importlib.machinery.ModuleSpec("__main__", None)
    try:
        yield
    finally:
        main.__spec__ = None


def open_client(workers: int | None, scheduler: Any, n_tasks: int):
    """(client, cluster, description, close_client); cluster is None unless started here."""
    from distributed import Client

    if scheduler is not None:
        if isinstance(scheduler, Client):
            return scheduler, None, f"existing client {scheduler.scheduler.address}", False
        try:
            client = Client(str(scheduler), timeout="10s")
        except Exception as exc:  # noqa: BLE001 - report the address
            raise SweepError(f"--scheduler {scheduler}: cannot connect ({one_line(exc)})") \
                from None
        return client, None, f"cluster at {scheduler}", True
    n = workers if workers is not None else _default_workers()
    n = min(n, max(1, n_tasks)) if n >= 1 else n
    cluster = _start_local_cluster(n)
    client = Client(cluster)
    return client, cluster, f"LocalCluster({n} worker process(es) x 1 thread)", True


def dashboard_address(dashboard: bool | str | None) -> tuple[str, bool]:
    """(address of the scheduler's HTTP server, whether it serves the dashboard).

    The dashboard is off unless asked for; ``True`` serves it on a free port of the
    loopback interface, a string is used as the address (e.g. ``"0.0.0.0:8787"`` to expose
    it on purpose). Off, the HTTP server (health checks only) also listens on loopback.
    """
    if dashboard is None or dashboard is False:
        return "127.0.0.1:0", False
    if dashboard is True:
        return "127.0.0.1:0", True
    return str(dashboard), True


def _start_local_cluster(n: int, dashboard: bool | str | None = None):
    from distributed import LocalCluster

    if n < 1:
        raise SweepError(f"--workers: must be >= 1, got {n}")
    try:
        with _main_not_reimported():
            address, show = dashboard_address(dashboard)
            # scheduler and workers listen on 127.0.0.1 only
            return LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                host="127.0.0.1", dashboard_address=address,
                                scheduler_kwargs={"dashboard": show},
                                silence_logs=logging.ERROR)
    except Exception as exc:  # noqa: BLE001 - report why
        raise SweepError(f"cannot start a local Dask cluster ({one_line(exc)})") from None


@contextlib.contextmanager
def local_client(workers: int | None = None, dashboard: bool | str | None = None
                 ) -> Iterator[Any]:
    """A local cluster for several sweeps: ``with local_client(2) as c: run_sweep(...,
    scheduler=c)``.

    Single-threaded worker processes (default: one per usable core), started like the
    cluster of :func:`run_sweep` (safe from an unguarded script); closed on exit. Reusing
    one cluster saves the start-up and the workers' warm-up (imports) of every sweep.
    ``dashboard``: see :func:`dashboard_address` (default off).
    """
    from distributed import Client

    cluster = _start_local_cluster(workers if workers is not None else _default_workers(),
                                   dashboard)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()
