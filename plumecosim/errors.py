"""The one exception base class of plumecosim.

Every error the package raises on purpose derives from :class:`PlumecosimError`; its message is one
line for the user (``file: key: what was wrong; expected ...``) and ``exit_code`` is what the
command line exits with (0 ok, 1 run failed, 2 bad input or usage, 3 build error).
"""

from __future__ import annotations

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT, EXIT_BUILD_ERROR = 0, 1, 2, 3


class PlumecosimError(Exception):
    """A known failure, reported as one line; the command line exits with :attr:`exit_code`."""

    exit_code = EXIT_BAD_INPUT


class CommandError(PlumecosimError):
    """A command's own failure (bad usage, a failed run): its message, and the exit code given."""

    def __init__(self, message: str, code: int = EXIT_BAD_INPUT):
        super().__init__(message)
        self.exit_code = code


class Stopped(KeyboardInterrupt):
    """A termination signal taken as Ctrl-C is (SIGTERM from a batch scheduler's time limit or a Dask
    nanny, SIGHUP from a closed terminal or ssh connection): the command stops where it is, and what
    ran is written and marked. ``signal_name`` names it in the messages."""

    def __init__(self, signal_name: str):
        super().__init__()
        self.signal_name = signal_name


def interruption(error: BaseException) -> str:
    """What stopped a command, as its messages name it: ``"Ctrl-C"`` or the signal's name."""
    return getattr(error, "signal_name", "Ctrl-C")


class Interrupted(KeyboardInterrupt):
    """Ctrl-C at a known stage: its message says where it came and what was written; still a
    KeyboardInterrupt, so a study that runs the stage stops as on any Ctrl-C."""
