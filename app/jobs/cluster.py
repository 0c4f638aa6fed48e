"""Job items on a Dask cluster: a ``concurrent.futures.Executor`` backed by ``distributed``.

``KVRES_EXECUTOR=dask`` runs the job runner's items on the cluster whose scheduler is at
``KVRES_DASK_SCHEDULER`` (``tcp://host:8786``), or, without an address, on a ``LocalCluster``
of ``KVRES_WORKERS`` worker processes started with the server. The runner keeps its guarantees
unchanged: it stores every result itself (progress, resume, no duplicates), and a cancelled
future cancels its Dask task. A worker that dies is restarted by its nanny and the scheduler
runs its tasks again on another worker; a task that kills ``allowed-failures + 1`` workers in a
row fails alone with ``KilledWorker``.

Workers read images at the paths the items name: the data must be on a filesystem the workers
share, mounted where :class:`PathMap` says (``KVRES_WORKER_PATHS=/srv/kvres=/mnt/kvres``), or
images may be mapped to fsspec URLs (``/srv/kvres/images=s3://bucket/images``).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable
from concurrent.futures import Executor, Future, InvalidStateError
from concurrent.futures import wait as futures_wait
from dataclasses import dataclass
from typing import Any, ParamSpec, TypeVar

__all__ = ["DaskExecutor", "PathMap", "make_dask_executor"]

log = logging.getLogger(__name__)

_P = ParamSpec("_P")
_T = TypeVar("_T")


@dataclass(frozen=True)
class PathMap:
    """Server path prefixes and where the workers see them (a path or an fsspec URL).

    >>> m = PathMap.parse("/srv/kvres=/mnt/kvres, /data/img=s3://bucket/img")
    >>> m.to_worker("/srv/kvres/score_maps/a.npy")
    '/mnt/kvres/score_maps/a.npy'
    >>> m.to_worker("/data/img/p1_left.png")
    's3://bucket/img/p1_left.png'
    >>> m.to_worker("/elsewhere/x.png")
    '/elsewhere/x.png'
    """

    pairs: tuple[tuple[str, str], ...] = ()

    @classmethod
    def parse(cls, text: str | None) -> PathMap:
        """``SERVER=WORKER`` pairs separated by commas; an empty text maps nothing."""
        pairs = []
        for part in (text or "").split(","):
            if not part.strip():
                continue
            server, sep, worker = part.strip().partition("=")
            if not sep or not server or not worker:
                raise ValueError(
                    f"KVRES_WORKER_PATHS entry {part.strip()!r} is not SERVER_PREFIX=WORKER_PREFIX"
                )
            pairs.append((server.rstrip("/"), worker.rstrip("/")))
        # The longest prefix first, so /a/b wins over /a.
        return cls(tuple(sorted(pairs, key=lambda p: -len(p[0]))))

    def to_worker(self, path: str) -> str:
        """``path`` as the workers see it."""
        for server, worker in self.pairs:
            if path == server or path.startswith(server + "/"):
                return worker + path[len(server) :]
        return path


class DaskExecutor(Executor):
    """Submits to a ``distributed.Client``; owns the client (and the local cluster, if any).

    Each result is fetched as soon as its task ends and the task is then released, so a
    finished task's result does not stay in a worker's memory (where a later death of that
    worker would make the scheduler compute it again).

    Parameters
    ----------
    client : distributed.Client
    cluster : distributed.LocalCluster, optional
        Closed with the executor when given.
    """

    def __init__(self, client: Any, cluster: Any = None) -> None:
        self._client = client
        self._cluster = cluster
        self._tasks: dict[Any, Future[Any]] = {}
        self._lock = threading.Lock()
        self._closed = False

    @property
    def client(self) -> Any:
        return self._client

    @property
    def _broken(self) -> bool:
        """What the runner's health check reads: the scheduler is out of reach."""
        return bool(self._closed or self._client.status != "running")

    def worker_slots(self) -> int:
        """Threads of the cluster's workers now (at least 1)."""
        threads: dict[str, int] = self._client.nthreads()
        return max(1, sum(threads.values()))

    def submit(self, fn: Callable[_P, _T], /, *args: _P.args, **kwargs: _P.kwargs) -> Future[_T]:
        if self._closed:
            raise RuntimeError("cannot submit to a Dask executor after shutdown")
        task = self._client.submit(fn, *args, pure=False, **kwargs)
        out: Future[_T] = Future()
        with self._lock:
            self._tasks[task] = out
        out.add_done_callback(lambda f: task.cancel() if f.cancelled() else None)
        self._client.loop.add_callback(self._transfer, task, out)
        return out

    async def _transfer(self, task: Any, out: Future[Any]) -> None:
        """Copy the task's outcome to ``out`` (on the client's event loop), release the task."""
        try:
            outcome = await task._result(raiseit=False)
            if task.status == "cancelled":
                out.cancel()
                out.set_running_or_notify_cancel()  # wakes concurrent.futures.wait
            elif task.status == "finished":
                out.set_result(outcome)
            else:
                _, exc, tb = outcome
                out.set_exception(exc.with_traceback(tb))
        except InvalidStateError:
            pass  # cancelled by the runner meanwhile
        except Exception as exc:  # the scheduler went away
            with contextlib.suppress(InvalidStateError):
                out.set_exception(exc)
        finally:
            with self._lock:
                self._tasks.pop(task, None)
            task.release()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Cancel (or wait for) the tasks submitted here, then close the client and cluster."""
        if self._closed:
            return
        self._closed = True
        with self._lock:
            pending = dict(self._tasks)
        if pending and (cancel_futures or not wait):
            self._client.cancel(list(pending))
        elif pending:
            # The outcomes as the runner sees them; the client is not the process's default,
            # so distributed.wait (which looks for one) cannot be used here.
            futures_wait(list(pending.values()))
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_dask_executor(
    *, scheduler: str | None, workers: int, allowed_failures: int = 2
) -> DaskExecutor:
    """A client of the scheduler at ``scheduler``, or of a new ``LocalCluster``.

    ``workers`` processes of one thread each for the local cluster; ``allowed_failures``
    is how often a task may lose its worker before it fails (local cluster only: a remote
    scheduler has its own ``distributed.scheduler.allowed-failures``).
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        log.info("job items run on the Dask scheduler at %s", scheduler)
        return DaskExecutor(Client(scheduler, set_as_default=False))  # type: ignore[no-untyped-call]
    config = {
        "distributed.scheduler.allowed-failures": allowed_failures,
        # One task per worker thread: a dying worker then takes only its own task's count up.
        "distributed.scheduler.worker-saturation": 1.0,
    }
    with dask.config.set(config):
        cluster = LocalCluster(  # type: ignore[no-untyped-call]
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address="127.0.0.1:0",
            host="127.0.0.1",
        )
    client = Client(cluster, set_as_default=False)  # type: ignore[no-untyped-call]
    return DaskExecutor(client, cluster)
