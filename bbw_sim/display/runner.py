"""The display in its own process: read the latest snapshot, draw, flip, 20 times a second.

:class:`DisplayProcess` starts a child process (``spawn`` by default: a fresh
SDL, nothing inherited from a control process that may hold threads or a CAN
socket) that

* opens a real window or SDL's dummy driver (:func:`choose_driver`),
* every frame reads the latest :class:`~.snapshot.Snapshot` from the
  :class:`~.snapshot.SharedSnapshot` (never waiting for the writer), draws it
  with the :class:`~.renderer.Renderer` and flips; optionally saves
  ``frame_000001.png``, ``frame_000002.png`` ... into ``record_frames_dir``,
* between frames polls the keyboard at ``event_poll_hz`` (E-stop latency
  <= 10 ms by default) and forwards keys (:mod:`.keys`),
* stops when asked (:meth:`DisplayProcess.stop`), when its parent process
  disappears, or on an error.  On an error it first **sets the E-stop flag**:
  a subject without a working display has lost the E-stop key.

The control side only touches shared memory: publishing a snapshot and polling
the E-stop flag cost well under a microsecond each, and nothing the display
does (or fails to do) can block them.
"""

from __future__ import annotations

import ctypes
import logging
import math
import multiprocessing as mp
import os
import signal
import sys
import time
import traceback
from pathlib import Path
from typing import Any

from ..config.display import DisplayConfig, default_frame_rate_hz, default_lead_width_m, load_display_config
from ..errors import UserError
from .channels import EStopFlag, EventChannel, SharedFlag
from .snapshot import SharedSnapshot

__all__ = ["DRIVERS", "choose_driver", "DisplayProcess", "run_display"]

log = logging.getLogger(__name__)

DRIVERS = ("auto", "window", "dummy")
"""Accepted ``driver`` arguments and ``BBW_DISPLAY`` values."""

ENV_VAR = "BBW_DISPLAY"
_DRIVER_CODES = {0: None, 1: "window", 2: "dummy"}
_EXIT_ERROR = 1


def choose_driver(requested: str | None = None) -> str:
    """Resolve the video driver: ``"window"`` or ``"dummy"``.

    Precedence: the ``requested`` argument, then the environment variable
    ``BBW_DISPLAY`` (``window`` | ``dummy`` | ``auto``), then automatic:
    ``dummy`` if ``SDL_VIDEODRIVER=dummy`` is already set, ``window`` if
    ``DISPLAY`` or ``WAYLAND_DISPLAY`` is set or the platform always has a
    screen (Windows, macOS), ``dummy`` otherwise.  An automatic ``window`` that
    fails to open falls back to ``dummy`` with a warning; an explicit one is an error.
    """
    choice = (requested or os.environ.get(ENV_VAR) or "auto").strip().lower()
    if choice not in DRIVERS:
        source = "driver argument" if requested else f"environment variable {ENV_VAR}"
        raise UserError(f"display: {source} is {choice!r}; allowed: {', '.join(DRIVERS)}")
    if choice != "auto":
        return choice
    if os.environ.get("SDL_VIDEODRIVER", "").lower() == "dummy":
        return "dummy"
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or sys.platform in ("win32", "darwin"):
        return "window"
    return "dummy"


def _is_auto(requested: str | None) -> bool:
    return (requested or os.environ.get(ENV_VAR) or "auto").strip().lower() == "auto"


def _open_screen(cfg: DisplayConfig, driver: str, allow_fallback: bool) -> tuple[Any, str]:
    """Initialise pygame's display with ``driver``; return (screen surface, driver used)."""
    import pygame

    if driver == "dummy":
        os.environ["SDL_VIDEODRIVER"] = "dummy"
    elif os.environ.get("SDL_VIDEODRIVER", "").lower() == "dummy":
        del os.environ["SDL_VIDEODRIVER"]
    size = (cfg.window.width_px, cfg.window.height_px)
    flags = pygame.FULLSCREEN if (cfg.window.fullscreen and driver == "window") else 0
    try:
        pygame.display.init()
        screen = pygame.display.set_mode(size, flags)
    except pygame.error as exc:
        if driver == "dummy" or not allow_fallback:
            raise
        print(f"bbw-sim display: no window ({exc}); using SDL's dummy driver", file=sys.stderr)
        pygame.display.quit()
        os.environ["SDL_VIDEODRIVER"] = "dummy"
        pygame.display.init()
        screen = pygame.display.set_mode(size)
        driver = "dummy"
    pygame.display.set_caption(cfg.window.title)
    if driver == "window":
        pygame.mouse.set_visible(not cfg.window.fullscreen)
    return screen, driver


def run_display(
    shared: SharedSnapshot,
    estop: EStopFlag,
    events: EventChannel | None,
    stop: Any,
    cfg: DisplayConfig,
    *,
    lead_width_m: float | None = None,
    driver: str = "dummy",
    allow_fallback: bool = False,
    record_frames_dir: str | Path | None = None,
    frame_rate_hz: float | None = None,
    ready: Any = None,
    status: Any = None,
    parent_pid: int | None = None,
) -> int:
    """The display loop (body of the child process; usable in-process too). Returns frames drawn.

    ``stop`` and ``ready`` are flags with ``is_set()`` / ``set()``
    (:class:`~.channels.SharedFlag` across processes); ``status`` is an
    optional shared int64 array ``[frames drawn, late frames, driver code]``;
    the loop also ends when its parent is no longer ``parent_pid`` (orphaned).
    """
    import pygame

    from .keys import KeyHandler, pump_events
    from .renderer import Renderer

    rate = frame_rate_hz if frame_rate_hz is not None else default_frame_rate_hz()
    if lead_width_m is None:
        lead_width_m = default_lead_width_m()
    if not (rate > 0 and math.isfinite(rate)):
        raise ValueError(f"frame_rate_hz must be positive, got {rate!r}")
    period = 1.0 / rate
    poll = 1.0 / max(cfg.event_poll_hz, rate)
    record = Path(record_frames_dir) if record_frames_dir is not None else None
    if record is not None:
        record.mkdir(parents=True, exist_ok=True)

    screen, used = _open_screen(cfg, driver, allow_fallback)
    pygame.font.init()
    renderer = Renderer(cfg, lead_width_m)
    handler = KeyHandler(estop, events)
    if status is not None:
        status[2] = {"window": 1, "dummy": 2}[used]
    if ready is not None:
        ready.set()

    snap = None
    frames = late = 0
    next_frame = time.monotonic()
    try:
        while not stop.is_set():
            now = time.monotonic()
            if now < next_frame:
                pump_events(handler, snap)
                time.sleep(min(poll, next_frame - now))
                continue
            latest = shared.read()
            if latest is not None:
                snap = latest
            pump_events(handler, snap)
            renderer.draw(snap, screen, estop_requested=estop.is_set())
            pygame.display.flip()
            frames += 1
            if record is not None:
                pygame.image.save(screen, str(record / f"frame_{frames:06d}.png"))
            next_frame += period
            if next_frame <= time.monotonic():  # overran a whole period: do not try to catch up
                late += 1
                next_frame = time.monotonic() + period
            if status is not None:
                status[0], status[1] = frames, late
            if parent_pid is not None and os.getppid() != parent_pid:  # the control process is gone
                break
    finally:
        pygame.display.quit()
    return frames


def _child_main(shared, estop, events, stop, ready, status, cfg, kwargs) -> None:
    """Entry point of the display process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the parent, which stops us
    # SDL would turn SIGINT/SIGTERM into a QUIT event: keep SIGTERM fatal so terminate() works
    os.environ["SDL_NO_SIGNAL_HANDLERS"] = "1"
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        run_display(shared, estop, events, stop, cfg, ready=ready, status=status, **kwargs)
    except BaseException:
        estop.set()  # fail safe: without a display the subject has no E-stop key
        traceback.print_exc()
        sys.stderr.flush()
        if events is not None:
            events.close(flush=False)
        sys.exit(_EXIT_ERROR)
    if events is not None:
        events.close()


class DisplayProcess:
    """The subject's display in its own process.

    >>> shared = SharedSnapshot()
    >>> display = DisplayProcess(shared, lead_width_m=vehicle.lead_car.width_m).start()
    >>> ...                       # 1 kHz loop: shared.write(...), display.estop.is_set(), display.events.poll()
    >>> display.stop()

    ``driver`` is ``"auto"`` (default), ``"window"`` or ``"dummy"`` (see
    :func:`choose_driver`); ``frame_rate_hz`` is the loop's display rate
    (timing.yaml ``display_rate_hz``; read from the packaged default if None); ``estop`` lets several components share one
    flag (a new one is made otherwise).  ``start_method`` is any
    multiprocessing start method; ``spawn`` is the robust default.
    """

    def __init__(
        self,
        shared: SharedSnapshot,
        cfg: DisplayConfig | None = None,
        *,
        lead_width_m: float | None = None,
        driver: str | None = None,
        record_frames_dir: str | Path | None = None,
        frame_rate_hz: float | None = None,
        estop: EStopFlag | None = None,
        start_method: str = "spawn",
    ) -> None:
        if lead_width_m is None:
            lead_width_m = default_lead_width_m()
        if not (lead_width_m > 0 and math.isfinite(lead_width_m)):
            raise ValueError(f"lead_width_m must be a positive number of metres, got {lead_width_m!r}")
        if frame_rate_hz is not None and not (frame_rate_hz > 0 and math.isfinite(frame_rate_hz)):
            raise ValueError(f"frame_rate_hz must be positive, got {frame_rate_hz!r}")
        self.cfg = cfg if cfg is not None else load_display_config()
        self.driver = choose_driver(driver)
        self._allow_fallback = _is_auto(driver)
        self.shared = shared
        self.ctx = mp.get_context(start_method)
        self.estop = estop if estop is not None else EStopFlag()
        self.events = EventChannel(self.ctx)
        self._stop = SharedFlag()  # lock-free on purpose: see SharedFlag
        self._ready = SharedFlag()
        self._status = mp.RawArray(ctypes.c_int64, 3)
        self._kwargs = {
            "lead_width_m": float(lead_width_m),
            "driver": self.driver,
            "allow_fallback": self._allow_fallback,
            "record_frames_dir": None if record_frames_dir is None else str(record_frames_dir),
            "frame_rate_hz": frame_rate_hz,
            "parent_pid": None,  # set in start()
        }
        self._process: Any = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> DisplayProcess:
        """Start the child process and return immediately (see :meth:`wait_ready`)."""
        if self._process is not None:
            raise RuntimeError("DisplayProcess already started")
        log.info("display: starting (%s driver, %s start method)", self.driver, self.ctx.get_start_method())
        self._kwargs["parent_pid"] = os.getpid()
        self._process = self.ctx.Process(
            target=_child_main,
            name="bbw-display",
            args=(self.shared, self.estop, self.events, self._stop, self._ready, self._status, self.cfg, self._kwargs),
            daemon=True,
        )
        self._process.start()
        return self

    def wait_ready(self, timeout_s: float = 10.0) -> bool:
        """Wait (outside the control loop!) until the window is open; False on timeout or crash."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._ready.is_set():
                return True
            if self._process is None or not self._process.is_alive():
                return False
            time.sleep(0.01)
        return self._ready.is_set()

    def stop(self, timeout_s: float = 2.0) -> int | None:
        """Ask the display to stop, join with ``timeout_s``, then terminate/kill; return its exit code."""
        p = self._process
        if p is None:
            return None
        self._stop.set()
        p.join(timeout_s)
        if p.is_alive():
            log.warning("display: did not stop within %.1f s; terminating", timeout_s)
            p.terminate()
            p.join(1.0)
        if p.is_alive():
            p.kill()
            p.join(1.0)
        return p.exitcode

    def __enter__(self) -> DisplayProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ state
    def is_alive(self) -> bool:
        """True while the display process runs (the control loop may treat False as a fault)."""
        return self._process is not None and self._process.is_alive()

    @property
    def pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    @property
    def exitcode(self) -> int | None:
        return None if self._process is None else self._process.exitcode

    @property
    def frames_drawn(self) -> int:
        """Frames drawn so far (shared counter)."""
        return int(self._status[0])

    @property
    def late_frames(self) -> int:
        """Frames that overran their whole period (the display then skips, never catches up)."""
        return int(self._status[1])

    @property
    def driver_used(self) -> str | None:
        """``"window"`` or ``"dummy"`` once the child opened its screen (after any fallback)."""
        return _DRIVER_CODES.get(int(self._status[2]))
