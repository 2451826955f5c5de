"""Child processes that never outlive the process that started them."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def exit_with_parent(poll_s: float = 0.5) -> None:
    """End this process as soon as its parent dies, however it died (a SIGKILL runs no cleanup in
    the parent, and a pool worker would otherwise go on writing into a folder nobody owns).

    On Linux the kernel kills it (the parent-death signal, which needs no Python thread to run,
    even while a C++ solver holds the GIL); everywhere a watchdog thread also polls for the parent."""
    import multiprocessing

    started_by = multiprocessing.parent_process()  # known to a spawned child from its start, unlike getppid()
    parent = started_by.pid if started_by is not None else os.getppid()
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # it died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
