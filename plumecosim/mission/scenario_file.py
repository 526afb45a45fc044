"""What ``plumecosim run`` asks of a file before it imports the run: is it a scenario, and where does
its run go. Imports nothing but the standard library, so that the command can start its workers
(:func:`~plumecosim.mission.workers.start_early`) before its own imports."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path


def default_out_dir(scenario: Path) -> Path:
    """A fresh folder ``runs/<scenario>-<date-time>`` in the current directory."""
    return Path("runs") / f"{scenario.stem}-{datetime.now():%Y%m%d-%H%M%S}"


def is_scenario(path: str | Path) -> bool:
    """True if the system file has a ``[scenario]`` table."""
    import tomllib

    try:
        return "scenario" in tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False  # load_system reports what is wrong with the file
