"""The Dask cluster of a batch: a private LocalCluster, or an existing (trusted) scheduler.

The LocalCluster runs ``workers`` processes of one thread each, bound to 127.0.0.1,
with a memory limit per worker (Dask pauses, then restarts a worker that exceeds
it) and worker scratch in a private temporary folder (mode 0700, removed after).
An existing cluster is reached with ``Client(address)``; a ``tls://`` address uses
the certificates of Dask's configuration (``distributed.comm.tls.*``). Dask runs
whatever its clients send: use it only on clusters you trust.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .._version import __version__
from ..errors import EnvironmentProblem, Pop3dError

__all__ = ["Cluster", "open_cluster", "check_workers"]


@dataclass
class Cluster:
    """An open Dask client and what it is connected to.

    Attributes
    ----------
    client : distributed.Client
    description : str, e.g. ``LocalCluster (2 worker processes) tcp://127.0.0.1:40123``.
    dashboard : str or None, the dashboard address (None without bokeh).
    """

    client: object
    description: str
    dashboard: str | None


def _has_bokeh() -> bool:
    return importlib.util.find_spec("bokeh") is not None


@contextlib.contextmanager
def open_cluster(scheduler: str | None = None, workers: int = 2, memory_limit: str = "auto",
                 connect_timeout_s: float = 20.0):
    """Yield a :class:`Cluster`; a LocalCluster made here is closed (and its scratch removed) on exit.

    Parameters
    ----------
    scheduler : str, optional
        Address of an existing scheduler (``tcp://host:8786``, ``tls://...``); None: a LocalCluster.
    workers : int
        LocalCluster worker processes (one thread each).
    memory_limit : str
        Per worker, e.g. ``"2GB"``; ``"auto"``: the machine's memory shared among the workers.
    """
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{connect_timeout_s}s")
        except (OSError, TimeoutError) as exc:
            raise EnvironmentProblem(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
        try:
            yield Cluster(client, f"{scheduler} (existing cluster)", _dashboard(client))
        finally:
            client.close()
        return
    if workers < 1:
        raise Pop3dError(f"--workers: must be >= 1, got {workers}")
    scratch = tempfile.mkdtemp(prefix="pop3d-batch-")
    cluster = client = None
    try:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               memory_limit=memory_limit, local_directory=scratch,
                               dashboard_address="127.0.0.1:0",   # its HTTP server too: local, free port
                               silence_logs=logging.ERROR)
        client = Client(cluster)
        yield Cluster(client, f"LocalCluster ({workers} worker process{'es' if workers != 1 else ''}, memory limit "
                              f"{memory_limit} each) "
                              f"{cluster.scheduler_address}", _dashboard(client))
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        shutil.rmtree(scratch, ignore_errors=True)


def _dashboard(client) -> str | None:
    if not _has_bokeh():
        return None
    with contextlib.suppress(Exception):
        return client.dashboard_link
    return None


def _worker_view(root: str) -> dict:
    """Run on each worker: can it read ``root``, and which pop3d does it import."""
    p = Path(root)
    ok = p.is_dir() and os.access(p, os.R_OK | os.X_OK)
    return {"root": ok, "pop3d": __version__}


def check_workers(cluster: Cluster, root, wait_s: float = 30.0) -> int:
    """Before submitting: every worker sees ``root`` and runs this pop3d version; returns the worker count.

    Raises
    ------
    EnvironmentProblem
        No workers, a worker that cannot read ``root`` (another machine without the
        shared folder), or a worker with another pop3d version.
    """
    client = cluster.client
    try:
        client.wait_for_workers(1, timeout=wait_s)
    except (TimeoutError, OSError):
        raise EnvironmentProblem(f"{cluster.description}: no workers joined within {wait_s:g} s") from None
    try:
        views = client.run(_worker_view, str(Path(root).resolve()))
    except Exception as exc:  # noqa: BLE001 - e.g. ModuleNotFoundError on a worker without pop3d
        raise EnvironmentProblem(f"the workers cannot run pop3d: {type(exc).__name__}: {exc}") from None
    blind = sorted(w for w, v in views.items() if not v["root"])
    if blind:
        raise EnvironmentProblem(f"{root}: not readable on worker(s) {', '.join(blind)}; "
                                 "every worker must see the dataset root at the same path")
    other = sorted(f"{w} (pop3d {v['pop3d']})" for w, v in views.items() if v["pop3d"] != __version__)
    if other:
        raise EnvironmentProblem(f"worker(s) run another pop3d than this one ({__version__}): {', '.join(other)}")
    return len(views)
