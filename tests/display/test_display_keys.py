"""Keys: 1-5 are the five responses in order; Esc/E sets the shared E-stop flag at once."""

from __future__ import annotations

import multiprocessing as mp
import os
import time

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame  # noqa: E402
import pytest  # noqa: E402

from bbw_sim.display import RESPONSES, DisplayEvent, EStopFlag, EventChannel, EventKind, Phase, Snapshot  # noqa: E402
from bbw_sim.display.keys import KeyHandler, key_to_response, pump_events  # noqa: E402

SPAWN = mp.get_context("spawn")
RATING = Snapshot(t_s=42.0, phase=Phase.RATING, trial=3)
DRIVING = Snapshot(t_s=40.0, phase=Phase.BRAKING, trial=3)


@pytest.fixture(scope="module", autouse=True)
def dummy_display():
    pygame.display.init()
    pygame.display.set_mode((64, 64))
    yield
    pygame.display.quit()


def post_key(key: int) -> None:
    pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=key, mod=0, unicode="", scancode=0))


def test_keys_1_to_5_are_the_five_responses_in_order() -> None:
    labels = ["definitely dry", "maybe dry", "undeterminable", "maybe wet/icy", "definitely wet/icy"]
    keys = [pygame.K_1, pygame.K_2, pygame.K_3, pygame.K_4, pygame.K_5]
    got = [key_to_response(k) for k in keys]
    assert [r.label for r in got] == labels
    assert [r.index for r in got] == [0, 1, 2, 3, 4]
    assert [r.code for r in got] == [-2, -1, 0, 1, 2]
    assert list(RESPONSES) == got
    assert [key_to_response(k) for k in (pygame.K_KP1, pygame.K_KP5)] == [RESPONSES[0], RESPONSES[4]]
    assert key_to_response(pygame.K_6) is None and key_to_response(pygame.K_0) is None


def test_signed_code_gives_the_papers_score() -> None:
    # sec. 4.3: "maybe dry" on a wet road scores -1; "definitely wet/icy" on a wet road +2
    wet_score = {r.label: r.code for r in RESPONSES}
    dry_score = {r.label: -r.code for r in RESPONSES}
    assert wet_score["maybe dry"] == -1 and wet_score["definitely wet/icy"] == 2
    assert dry_score["definitely dry"] == 2 and dry_score["maybe wet/icy"] == -1
    assert wet_score["undeterminable"] == dry_score["undeterminable"] == 0


def test_estop_key_sets_the_shared_flag_through_pygames_queue() -> None:
    for key in (pygame.K_ESCAPE, pygame.K_e):
        flag = EStopFlag()
        handler = KeyHandler(flag)
        pygame.event.clear()
        post_key(key)
        assert not flag.is_set()
        events = pump_events(handler, DRIVING)
        assert flag.is_set()
        assert events == [DisplayEvent(EventKind.ESTOP, 0, 3, 40.0)]
        flag.clear()
        assert not flag.is_set()


def test_estop_works_on_every_screen_and_without_a_snapshot() -> None:
    for snap in [None, *(Snapshot(phase=p) for p in Phase)]:
        flag = EStopFlag()
        KeyHandler(flag).handle(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_ESCAPE), snap)
        assert flag.is_set()


def test_rating_keys_count_only_on_the_rating_screen() -> None:
    handler = KeyHandler(EStopFlag())
    pygame.event.clear()
    post_key(pygame.K_4)
    assert pump_events(handler, DRIVING) == []
    for key, code in zip((pygame.K_1, pygame.K_2, pygame.K_3, pygame.K_4, pygame.K_5), (-2, -1, 0, 1, 2)):
        post_key(key)
        assert pump_events(handler, RATING) == [DisplayEvent(EventKind.RATING, code, 3, 42.0)]


def test_pause_and_quit() -> None:
    handler = KeyHandler(EStopFlag())
    pygame.event.clear()
    post_key(pygame.K_p)
    post_key(pygame.K_SPACE)
    pygame.event.post(pygame.event.Event(pygame.QUIT))
    kinds = [e.kind for e in pump_events(handler, DRIVING)]
    assert kinds == [EventKind.PAUSE, EventKind.PAUSE, EventKind.QUIT]
    assert not handler.estop.is_set()


def test_enter_is_continue() -> None:
    handler = KeyHandler(EStopFlag())
    pygame.event.clear()
    post_key(pygame.K_RETURN)
    post_key(pygame.K_KP_ENTER)
    assert [e.kind for e in pump_events(handler, DRIVING)] == [EventKind.CONTINUE, EventKind.CONTINUE]


def _child_presses_escape(flag: EStopFlag, channel: EventChannel) -> None:
    """Another process with its own (dummy) pygame: the display process, in miniature."""
    os.environ["SDL_VIDEODRIVER"] = "dummy"
    pygame.display.init()
    pygame.display.set_mode((64, 64))
    pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_ESCAPE, mod=0, unicode="", scancode=0))
    pump_events(KeyHandler(flag, channel), DRIVING)
    channel.close()


def test_estop_flag_and_event_cross_processes() -> None:
    flag = EStopFlag()
    channel = EventChannel(SPAWN)
    assert channel.poll() == []
    p = SPAWN.Process(target=_child_presses_escape, args=(flag, channel))
    p.start()
    p.join(20)
    assert p.exitcode == 0
    assert flag.is_set()  # what the 1 kHz loop polls every tick
    deadline = time.monotonic() + 5
    events: list[DisplayEvent] = []
    while not events and time.monotonic() < deadline:
        events = channel.poll()
        time.sleep(0.01)
    assert events == [DisplayEvent(EventKind.ESTOP, 0, 3, 40.0)]


def test_full_channel_drops_instead_of_blocking() -> None:
    channel = EventChannel(SPAWN, maxsize=2)
    ev = DisplayEvent(EventKind.PAUSE)
    results = [channel.put(ev) for _ in range(5)]  # a blocking put would hang here (pytest-timeout)
    assert results == [True, True, False, False, False] and channel.dropped == 3
    channel.close(flush=False)
