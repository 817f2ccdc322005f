"""The experimenter's key on the terminal that started the run: :class:`OperatorInput`.

A rig that latched a fault other than its watchdog (over-temperature, over-torque,
a second sender...) gets torque back only when the operator says so (hw/README.md,
simulator rule 6): the loop prompts once, and a line typed on the terminal (Enter)
re-arms.  A daemon thread blocks on ``stdin`` -- never the 1 kHz loop -- and
sets a flag the loop reads.  With no terminal (stdin at end of file: /dev/null,
nohup, CI) there is no operator, and the run stops instead of waiting for ever.
"""

from __future__ import annotations

import sys
import threading
from typing import IO


class OperatorInput:
    def __init__(self, stream: IO[str] | None = None) -> None:
        self._stream = sys.stdin if stream is None else stream
        self._lines = 0
        self._taken = 0
        self._eof = self._stream is None or self._stream.closed
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def start(self) -> OperatorInput:
        if not self._eof and self._thread is None:
            self._thread = threading.Thread(target=self._read, name="bbw-operator", daemon=True)
            self._thread.start()
        return self

    def _read(self) -> None:
        try:
            for _ in self._stream:
                with self._lock:
                    self._lines += 1
        except (OSError, ValueError):
            pass
        self._eof = True

    @property
    def present(self) -> bool:
        """False once stdin has ended: nobody can press the key."""
        return not self._eof or self._lines > self._taken

    def take(self) -> bool:
        """True (once per line) if the operator has pressed Enter since the last call."""
        with self._lock:
            if self._lines > self._taken:
                self._taken = self._lines
                return True
        return False

    def discard(self) -> None:
        """Forget lines typed before now (a key pressed before the prompt re-arms nothing)."""
        with self._lock:
            self._taken = self._lines
