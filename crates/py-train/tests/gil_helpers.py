"""Whether a native call releases the GIL: another Python thread must make progress during it."""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable


def other_thread_progress(call: Callable[[], object], tries: int = 5) -> int:
    """How far a spinning Python thread counted during `call()` (the best of `tries` calls).

    With a switch interval far longer than the call, a thread that holds the GIL through the
    whole native call lets the spinner run not at all during it; released, the spinner runs. No
    wall-time assertion: the spinner's progress is counted. Retried because a scheduler may
    starve the spinner once."""
    counter = [0]
    stop = threading.Event()
    started = threading.Event()

    def spin() -> None:
        started.set()
        while not stop.is_set():
            counter[0] += 1

    old_interval = sys.getswitchinterval()
    sys.setswitchinterval(1.0)
    spinner = threading.Thread(target=spin)
    progressed = 0
    try:
        spinner.start()
        started.wait()
        for _ in range(tries):
            before = counter[0]
            call()
            progressed = counter[0] - before
            if progressed > 0:
                break
    finally:
        stop.set()
        spinner.join()
        sys.setswitchinterval(old_interval)
    return progressed
