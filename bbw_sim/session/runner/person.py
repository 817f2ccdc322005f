"""A real subject between trials, at the display: the road question, the practice prompt, the
break and end screens."""

from __future__ import annotations

import signal
import time
from typing import Any

from ...phases import Phase

#: A display RATING event's code (-2 definitely dry .. +2 definitely wet/icy) plus this is the
#: 1-5 response of summary.csv (bbw_sim.display.channels.RESPONSES, bbw_sim.session.scoring.Response).
RESPONSE_CODE_OFFSET = 3
PROMPT_POLL_S = 0.02  # s, how often the screens between trials look for a key
MESSAGE_PRACTICE_CONTINUE = 4  # display.yaml messages: "Practice. Press Enter when you feel confident ..."


class PersonAtDisplay:
    """A real subject between trials: the display's road question, the practice prompt, the break
    and end screens; the answers are the display's key events (keys 1-5, Enter).  Esc/E (E-stop) or a
    closed window stops the session (resumable), as Ctrl-C does."""

    def __init__(self, screen: Any, stop: dict[str, Any]) -> None:
        from ...display.channels import EventKind

        self.screen, self.stop, self.kinds, self.phase = screen, stop, EventKind, Phase

    def _events(self) -> list[Any]:
        evs = self.screen.events.poll()
        for e in evs:
            if e.kind in (self.kinds.ESTOP, self.kinds.QUIT):
                self.stop["signal"] = self.stop["signal"] or signal.SIGTERM
        return evs

    def rate(self, trial: int) -> tuple[int, float] | None:
        """Show the road question for ``trial`` (1-based) until the subject answers; (1-5, latency)."""
        self._events()  # keys pressed before the question are not answers
        self.screen.show(self.phase.RATING, trial=trial)
        t0 = time.monotonic()
        while self.stop["signal"] is None:
            for e in self._events():
                if e.kind == self.kinds.RATING and e.trial == trial:
                    self.screen.show(self.phase.IDLE)
                    return e.response + RESPONSE_CODE_OFFSET, time.monotonic() - t0
            time.sleep(PROMPT_POLL_S)
        return None

    def wants_to_go_on(self, seconds: float) -> bool:
        """After a practice trial: True if the subject pressed Enter within ``seconds``."""
        self._events()
        self.screen.show(self.phase.IDLE, message=MESSAGE_PRACTICE_CONTINUE)
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.stop["signal"] is None:
            if any(e.kind == self.kinds.CONTINUE for e in self._events()):
                self.screen.show(self.phase.IDLE)
                return True
            time.sleep(PROMPT_POLL_S)
        self.screen.show(self.phase.IDLE)
        return False

    def rest(self, seconds: float, bar: Any) -> None:
        """The break screen with its countdown, on the display and the experimenter's terminal."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0.0 and self.stop["signal"] is None:
            self.screen.show(self.phase.BREAK, t_s=left)
            bar.running(f"break · {left:.0f} s left")
            self._events()
            time.sleep(PROMPT_POLL_S)
        self.screen.show(self.phase.IDLE)

    def end(self, seconds: float) -> None:
        self.screen.show(self.phase.END)
        time.sleep(seconds)
