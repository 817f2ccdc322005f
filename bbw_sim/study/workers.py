"""Where the study's worker processes come from: one server process, started as the study starts,
imports and loads what a worker needs, once; each worker is a fork of it.

A spawned worker starts a new interpreter and imports everything itself: about 1.7 s before its
first driver (bbw_sim, the config schema, numba) and 1.6 s more in that driver (scipy.signal, which
pulls in scipy.stats: 1.0 s; the compiled kernels from numba's cache: 0.55 s), on each core.
Here that is done once, by multiprocessing's fork server, while the study's own process reads its
config and protocol, and a worker forked from the server starts at once (the README's "How fast").

:func:`context` gives the pool its multiprocessing context: the fork server when it runs with this
process's environment, else ``spawn``: on a platform without fork servers, when the server was not
started from the main thread (it dies with the thread that started it), or when the environment
changed since it started (a test that set ``BBW_SIM_JIT`` or ``NUMBA_CACHE_DIR``: a worker must see
what a spawned one would).

Dying together.  A worker must not outlive the study's process (kill -9 included), or it would go
on writing a driver that the resumed study runs again.  multiprocessing's server outlives its
client while a worker lives, so it is tied to the study's process here (:func:`die_with_parent`,
in the preload), and each worker to the server (``bbw_sim.study.executors._pool_worker_init``).

The server imports :data:`PRELOAD` (``set_forkserver_preload``) before it forks a worker; that
module's import is the warm-up, and nothing else imports it.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
from typing import Any

#: the module the server imports before it forks the first worker
PRELOAD = "bbw_sim.study.preload"
PR_SET_PDEATHSIG = 1  # linux/prctl.h: the signal a process gets when its parent dies

_lock = threading.Lock()
_server_env: dict[str, str] | None = None  # os.environ when this process started the server
_failed = False  # the server could not fork a worker: spawn from now on


def die_with_parent() -> None:
    """This process gets SIGKILL when the thread that made it ends (Linux; elsewhere nothing)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        return


def available() -> bool:
    return sys.platform.startswith("linux") and "forkserver" in multiprocessing.get_all_start_methods()


def start() -> None:
    """Start the server (if it is not running) so that it warms up while this process goes on; only
    from the main thread, on Linux."""
    global _server_env
    if _failed or not available() or threading.current_thread() is not threading.main_thread():
        return
    from multiprocessing import forkserver

    with _lock:
        multiprocessing.get_context("forkserver").set_forkserver_preload([PRELOAD])
        forkserver.ensure_running()
        if _server_env is None:
            _server_env = dict(os.environ)


def context() -> Any:
    """The context the study's pool makes its workers with."""
    with _lock:
        same = not _failed and _server_env is not None and _server_env == dict(os.environ)
    if same and threading.current_thread() is threading.main_thread():
        start()  # again, should the server have died: it is then started afresh, with this environment
        return multiprocessing.get_context("forkserver")
    return multiprocessing.get_context("spawn")


def server_pid() -> int | None:
    """In a worker forked from the server: the server's process id; else None."""
    mod = sys.modules.get(PRELOAD)
    return getattr(mod, "SERVER_PID", None)


def failed() -> None:
    """The server could not fork a worker (it died while warming up, say a crash loading numba's
    cache): this process's pools spawn their workers from now on."""
    global _failed
    with _lock:
        _failed = True
