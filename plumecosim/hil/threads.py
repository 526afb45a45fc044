"""The HIL's background threads (the serial link's reader, the fault proxy's forwarder): started as
named daemon threads, ended by setting their stop event and joining them."""

from __future__ import annotations

import threading
from collections.abc import Callable


def start_thread(target: Callable[[], None], name: str) -> threading.Thread:
    """Start ``target`` in a daemon thread called ``name`` (it ends with the process if left running)."""
    thread = threading.Thread(target=target, name=name, daemon=True)
    thread.start()
    return thread


def end_thread(stop: threading.Event, thread: threading.Thread | None, timeout: float = 5.0) -> None:
    """Ask a thread to end (its ``stop`` event) and wait for it, at most ``timeout`` seconds."""
    stop.set()
    if thread is not None:
        thread.join(timeout=timeout)
