"""How a run is stopped from outside: the signals every run handles alike, and its exit status then.

Its own module so that a run in simulated time (a session, a study's worker) can know them without
importing the real-time loop and its bus (python-can pulls in asammdf and pandas: half a second).
"""

from __future__ import annotations

import signal

#: Signals that stop a run cleanly (disable frames, SimFault shutdown, the log closed with its end event):
#: Ctrl-C, kill, a closed terminal or dropped ssh (SIGHUP), Ctrl-\ (SIGQUIT).
STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGQUIT)
EXIT_INTERRUPTED = 130  # exit status after Ctrl-C / SIGTERM (the shell's convention for SIGINT)
