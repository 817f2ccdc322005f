"""Where the chunks (:mod:`.chunks`) run: one after the other in this process (``--workers 1``),
on this machine's cores in worker processes (the default: one per core), or on Dask (``--dask
local``: a ``dask.distributed`` LocalCluster; ``--dask tcp://HOST:8786``: a running cluster;
``--out`` must then be a folder every worker mounts at the same path).

A worker process that dies makes its chunk run again (in a new pool; Dask does this by itself when
it loses a worker); a subject cut short is resumed from its last completed trial; a finished
subject is skipped.  Ctrl-C, or a chunk that reports a stop or an error, is a stop request
(DIR/.stop): the chunks already handed out start no further subject.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, CancelledError, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from .. import console
from ..errors import UserError
from . import workers as studyworkers
from .chunks import ChunkJob, SubjectResult, run_chunk
from .files import STOP_FILE
from .progress import POLL_S

DASK_CONNECT_TIMEOUT_S = 3.0  # s, an unreachable --dask address is refused after this long
#: Dask re-runs a chunk whose task failed this many times (a lost worker is re-run by Dask itself,
#: up to its distributed.scheduler.allowed-failures).
DASK_RETRIES = 2
MAX_POOL_RESTARTS = 3  # a pool whose worker process died is rebuilt this many times, then the study stops
DASK_ADDRESS = re.compile(r"(?:tcp|tls|ucx|inproc)://\S+")

#: What the study does with each chunk's results, as they come (in this process).
Report = Callable[[list[SubjectResult]], None]


def check_dask_address(dask: str | None) -> None:
    """Refuse, in one line, a --dask that is neither ``local`` nor a scheduler address."""
    if dask is not None and dask != "local" and not DASK_ADDRESS.fullmatch(dask):
        raise UserError(
            f"--dask {dask!r}: 'local' (a LocalCluster on this machine) or a scheduler address such as tcp://HOST:8786"
        )


def _pool_worker_init(parent: int) -> None:
    """A pool's worker process ends when the study's process dies (kill -9 included), so no orphan
    goes on writing a subject that a resumed study runs again: it dies with its parent, which is the
    study's process or the worker server (itself dying with the study's process)."""
    parent = studyworkers.server_pid() or parent
    studyworkers.die_with_parent()
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches a session through its own handler


def request_stop(jobs: Sequence[ChunkJob]) -> None:
    """Ctrl-C: the chunks already handed out start no further subject (the running ones end their trial
    when the signal reached them, their subject otherwise)."""
    if jobs:
        with contextlib.suppress(OSError):
            (Path(jobs[0].out) / STOP_FILE).touch()


def run_inline(jobs: Sequence[ChunkJob], report: Report) -> None:
    """The chunks one after the other in this process, up to the first that stops or fails."""
    for job in jobs:
        rs = run_chunk(job)
        report(rs)
        if any(r.status in ("stopped", "error") for r in rs):
            return


_PREFETCH: list[threading.Thread] = []


def _prefetch_analysis() -> None:
    """Import what the analysis needs (matplotlib, scipy.stats: about 1 s) in a thread of this process,
    once, while a core would idle (the workers' server warming up, or the last subject running on the
    other core); the analysis then starts at once."""
    if _PREFETCH:
        return

    def load() -> None:
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot  # noqa: F401
            import scipy.stats  # noqa: F401

            from ..analysis import sessions, study, table1  # noqa: F401
        except Exception:  # noqa: BLE001 - only a head start: the analysis imports (and reports) them again
            pass

    t = threading.Thread(target=load, name="study-analysis-imports", daemon=True)
    _PREFETCH.append(t)
    t.start()


def _submitted(ctx: Any, workers: int, jobs: Sequence[ChunkJob]) -> tuple[ProcessPoolExecutor, dict[Future, ChunkJob]]:
    """A pool of ``workers`` processes made with ``ctx``, and its futures of ``jobs``; a pool whose workers
    could not be made is shut down before the error propagates."""
    ex = ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_pool_worker_init, initargs=(os.getpid(),)
    )
    try:
        return ex, {ex.submit(run_chunk, j): j for j in jobs}
    except BaseException:
        ex.shutdown(wait=True, cancel_futures=True)
        raise


def run_pool(jobs: Sequence[ChunkJob], workers: int, report: Report) -> None:
    """The chunks on ``workers`` processes of this machine.  A worker process that dies breaks the pool:
    a new one runs the chunks not yet reported (their subjects resume), up to MAX_POOL_RESTARTS times."""
    left = list(jobs)
    for _attempt in range(MAX_POOL_RESTARTS + 1):
        ctx = studyworkers.context()
        forked = ctx.get_start_method() == "forkserver"
        if forked:
            _prefetch_analysis()  # the first submit waits for the server's warm-up (on one core): this core is free
        try:
            ex, futures = _submitted(ctx, workers, left)
        except (OSError, EOFError) as exc:  # (a submit forks the workers) the server died before it could
            if not forked:
                raise
            studyworkers.failed()
            console.warn(f"the workers' server failed ({type(exc).__name__}: {exc}); the workers start on their own")
            ex, futures = _submitted(studyworkers.context(), workers, left)
        reported: list[ChunkJob] = []
        broken = stop = False
        try:
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                if 0 < len(pending) < workers:
                    _prefetch_analysis()  # a core is free from here on: the analysis's imports go there
                for f in done:
                    try:
                        rs = f.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    except CancelledError:
                        continue
                    reported.append(futures[f])
                    report(rs)
                    if not stop and any(r.status in ("stopped", "error") for r in rs):
                        stop = True  # the others end their subject; no further subject starts
                        request_stop(left)
                        for p in pending:
                            p.cancel()
        except BaseException:
            request_stop(left)
            ex.shutdown(wait=True, cancel_futures=True)  # Ctrl-C: the running subjects end their trial
            raise
        left = [j for j in left if j not in reported]
        if not broken:  # every future is done: the idle workers exit (0.5 s) while the analysis runs
            ex.shutdown(wait=False)
            return
        ex.shutdown(wait=True, cancel_futures=True)
        if not left or stop:
            return
        console.warn(
            f"a worker process died; the chunks not finished (drivers "
            f"{', '.join(s.label for j in left for s in j.subjects)}) run again in a new pool"
        )
    raise UserError(
        f"worker processes died {MAX_POOL_RESTARTS + 1} times; the finished drivers are kept: "
        f"run the same command again to go on"
    )


def dask_client(address: str, workers: int) -> tuple[Any, Any]:
    """A Dask client on a new LocalCluster (``local``) or on the scheduler at ``address``; refused in
    one line when distributed is missing or the scheduler does not answer in DASK_CONNECT_TIMEOUT_S."""
    import logging

    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise UserError("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)
    try:
        if address == "local":
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            return Client(cluster), cluster
        return Client(address, timeout=DASK_CONNECT_TIMEOUT_S), None
    except (OSError, TimeoutError) as exc:
        raise UserError(
            f"--dask {address}: no Dask scheduler answers there within {DASK_CONNECT_TIMEOUT_S:g} s "
            f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); start one with "
            f"'dask scheduler' (README 'A study on a Dask cluster')"
        ) from None
    finally:
        quiet.setLevel(level)


def run_dask(jobs: Sequence[ChunkJob], client: Any, report: Report) -> None:
    """The chunks as Dask tasks (a task that raises is retried DASK_RETRIES times; a chunk whose worker
    is lost is re-run by the scheduler)."""
    from distributed import as_completed

    futures = [
        client.submit(run_chunk, j, pure=False, retries=DASK_RETRIES, key=f"bbw-study-{j.token}-{i}")
        for i, j in enumerate(jobs)
    ]
    try:
        for f in as_completed(futures):
            try:
                rs = f.result()
            except Exception as exc:  # KilledWorker (a chunk's worker lost too often), or a bug
                raise UserError(
                    f"a chunk failed on the Dask cluster: {type(exc).__name__}: "
                    f"{str(exc).splitlines()[0] if str(exc) else ''}; the finished drivers are "
                    f"kept: run the same command again to go on"
                ) from None
            report(rs)
            if any(r.status in ("stopped", "error") for r in rs):
                request_stop(jobs)  # a chunk still running starts no further subject
                client.cancel(futures)
                return
    except BaseException:
        request_stop(jobs)
        client.cancel(futures)
        raise


def close_dask(client: tuple[Any, Any]) -> None:
    """The client of :func:`dask_client` closed, then its LocalCluster if it made one."""
    client[0].close()
    if client[1] is not None:
        client[1].close()
