"""Long foreign calls that Ctrl-C can interrupt.

A signal reaches Python only between bytecodes, so a C function that runs for a minute (an FMU's
initialization spinning up a fine grid) would hold Ctrl-C back until it returns. :func:`call` runs
the function in a worker thread (ctypes releases the GIL) and waits for it in short slices, so that
KeyboardInterrupt is raised in the caller within ``poll`` seconds; the call itself goes on in its
thread, and its owner must then never touch (nor free) what the call uses.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


def call(function: Callable[..., Any], *args: Any, poll: float = 0.1) -> Any:
    """``function(*args)`` in a worker thread; KeyboardInterrupt in the caller within ``poll`` s.

    Examples
    --------
    >>> call(sum, [1, 2, 3])
    6
    """
    box: list[tuple[bool, Any]] = []

    def target() -> None:
        try:
            box.append((True, function(*args)))
        except BaseException as error:  # handed to the caller
            box.append((False, error))

    worker = threading.Thread(target=target, name="plumecosim-long-call", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(poll)
    ok, value = box[0]
    if not ok:
        raise value
    return value
