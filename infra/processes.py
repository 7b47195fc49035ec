"""Worker processes that end with the process that started them and leave Ctrl-C to it. Standard library only.

* :func:`die_with_parent` (first thing in a worker): the kernel kills the worker when its parent dies, also by
  ``kill -9`` (Linux ``PR_SET_PDEATHSIG``; elsewhere a thread polls the parent's pid);
* :func:`sigint_ignored` (around ``Process.start()``): the worker inherits an ignored SIGINT, so Ctrl-C in a terminal
  (sent to the whole process group) reaches only the parent, which closes its workers; no worker prints a traceback.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

_PR_SET_PDEATHSIG = 1
#: seconds between two checks of the parent's pid where the kernel cannot signal the parent's death
POLL_S = 0.5


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(POLL_S)
    os._exit(1)


def die_with_parent(parent_pid: int) -> None:
    """End this process as soon as ``parent_pid`` (the process that started it) is gone; call it first thing in the
    worker. Ends it at once if the parent died before the call. On Linux the kernel signals the end of the parent's
    thread that started the worker: start workers from a thread that lives as long as they do (the main thread)."""
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:  # the parent died before the kernel was told
        os._exit(1)
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True, name="parent-watch").start()


@contextmanager
def sigint_ignored() -> Iterator[None]:
    """SIGINT ignored inside the block (main thread only; elsewhere the block runs unchanged): processes started in it
    inherit the ignored signal, and Python keeps it ignored in them. A Ctrl-C inside the block itself (the few
    milliseconds of a ``Process.start()``) is dropped."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
