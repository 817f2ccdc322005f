"""DisplayProcess: its own process, dummy driver here, PNG frames, clean stop, never blocks the writer."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import statistics
import time

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame  # noqa: E402
import pytest  # noqa: E402

from bbw_sim.config.display import load_display_config  # noqa: E402
from bbw_sim.display import Phase, SharedSnapshot, Snapshot, visual_angle_rad  # noqa: E402
from bbw_sim.display.runner import DisplayProcess, choose_driver  # noqa: E402
from bbw_sim.errors import UserError  # noqa: E402

CFG = load_display_config()
WRITE_FOR_S = 0.5  # s the writer publishes at ~1 kHz while the display draws
MIN_FRAMES = 5  # frames the display must draw while the writer runs (a count, not a frame rate)
DRAW_DEADLINE_S = 30.0  # s: on a busy machine keep writing until MIN_FRAMES, but give up on a dead display


def test_display_process_renders_records_and_stops(tmp_path) -> None:
    shared = SharedSnapshot()
    frames_dir = tmp_path / "frames"
    display = DisplayProcess(shared, CFG, driver="dummy", record_frames_dir=frames_dir, lead_width_m=1.8)
    display.start()
    assert display.wait_ready(15), "display process did not come up"
    assert display.driver_used == "dummy"

    # the 1 kHz side: publish while the display draws, for WRITE_FOR_S and until it drew
    # MIN_FRAMES frames (however slow a busy machine makes it); time every write (printed only)
    costs = []
    t0 = time.monotonic()
    i = 0
    snap = None
    while time.monotonic() - t0 < WRITE_FOR_S or (
        display.frames_drawn < MIN_FRAMES and time.monotonic() - t0 < DRAW_DEADLINE_S
    ):
        gap = max(1.0, 40.0 - 30.0 * (time.monotonic() - t0))
        snap = Snapshot(i * 1e-3, gap, visual_angle_rad(1.8, gap), 25.0, Phase.BRAKING, trial=1)
        a = time.perf_counter_ns()
        shared.write(snap)
        costs.append(time.perf_counter_ns() - a)
        assert not display.estop.is_set()
        i += 1
        time.sleep(0.001)
    drawn_while_running = display.frames_drawn
    # every write landed, whole, while the display was reading the same memory
    assert shared.sequence == 2 * i and shared.read() == snap

    assert display.stop(timeout_s=5.0) == 0  # exit code 0: it stopped on request, not terminated
    assert not display.is_alive()

    files = sorted(p.name for p in frames_dir.iterdir())
    n = display.frames_drawn
    print(
        f"\nDisplayProcess: {n} frames ({display.late_frames} late) in {time.monotonic() - t0:.1f} s; "
        f"{i} writes, p50 {statistics.median(costs) / 1000:.2f} us, max {max(costs) / 1000:.1f} us "
        "(reported, not asserted)"
    )
    assert MIN_FRAMES <= drawn_while_running and n >= drawn_while_running
    assert files == [f"frame_{k:06d}.png" for k in range(1, n + 1)]
    last = pygame.image.load(str(frames_dir / files[-1]))
    assert last.get_size() == (CFG.window.width_px, CFG.window.height_px)
    assert not display.estop.is_set()  # a clean stop is not an E-stop


def test_stop_without_start() -> None:
    display = DisplayProcess(SharedSnapshot(), CFG, driver="dummy")
    assert display.stop() is None
    assert display.frames_drawn == 0 and display.driver_used is None


def test_a_crashing_display_sets_the_estop_flag(tmp_path) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("x")  # record_frames_dir cannot be created: the child fails at start
    display = DisplayProcess(SharedSnapshot(), CFG, driver="dummy", record_frames_dir=blocker / "frames")
    display.start()
    assert not display.wait_ready(15)
    display.stop(timeout_s=5.0)
    assert display.exitcode == 1
    assert display.estop.is_set()


def test_driver_choice(monkeypatch) -> None:
    for var in ("BBW_DISPLAY", "SDL_VIDEODRIVER", "DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)
    assert choose_driver() == ("window" if os.sys.platform in ("win32", "darwin") else "dummy")
    monkeypatch.setenv("DISPLAY", ":0")
    assert choose_driver() == "window"
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    assert choose_driver() == "dummy"
    monkeypatch.delenv("SDL_VIDEODRIVER")
    monkeypatch.setenv("BBW_DISPLAY", "dummy")
    assert choose_driver() == "dummy"
    assert choose_driver("window") == "window"  # the argument wins over the environment
    monkeypatch.setenv("BBW_DISPLAY", "hologram")
    with pytest.raises(UserError, match="BBW_DISPLAY"):
        choose_driver()
    with pytest.raises(UserError, match="argument"):
        choose_driver("vr")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_killed_display_neither_survives_nor_hangs_stop(sig) -> None:
    """SDL would turn SIGTERM into a QUIT event; the display disables that so terminate() works.

    And stop() after a hard death must return at once (with a multiprocessing.Event
    it could wait forever on the dead process's share of the Event's condition).
    """
    display = DisplayProcess(SharedSnapshot(), CFG, driver="dummy").start()
    assert display.wait_ready(15)
    time.sleep(0.2)  # most of the time is spent sleeping between frames
    os.kill(display._process.pid, sig)
    display._process.join(3.0)
    assert display._process.exitcode == -sig
    assert display.stop() == -sig  # returns (a hang would be caught by pytest-timeout)


def _start_display_then_die(conn) -> None:
    display = DisplayProcess(SharedSnapshot(), CFG, driver="dummy").start()
    display.wait_ready(15)
    conn.send(display._process.pid)
    conn.close()
    os._exit(0)  # no clean-up at all, as after SIGKILL


def _process_gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")  # exited, not yet reaped
    except FileNotFoundError:
        return True


def test_an_orphaned_display_exits() -> None:  # Linux (/proc), like the whole project
    ctx = mp.get_context("spawn")
    here, there = ctx.Pipe()
    parent = ctx.Process(target=_start_display_then_die, args=(there,))
    parent.start()
    assert here.poll(30)
    pid = here.recv()
    parent.join(5)
    deadline = time.monotonic() + 3.0
    while not _process_gone(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    if not _process_gone(pid):
        os.kill(pid, signal.SIGKILL)
        pytest.fail("the display outlived its parent")
