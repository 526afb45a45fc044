"""What ``plumecosim run`` asks of a file before it imports the run: is it a scenario, and where does
its run go. Imports nothing but the standard library, so that the command can start its workers
(:func:`~plumecosim.mission.workers.start_early`) before its own imports."""

from __future__ import annotations

import re
from datetime import datetime
from pathlib import Path


def default_out_dir(scenario: Path) -> Path:
    """A fresh folder ``runs/<scenario>-<date-time>`` in the current directory."""
    return Path("runs") / f"{scenario.stem}-{datetime.now():%Y%m%d-%H%M%S}"


def is_scenario(path: str | Path) -> bool:
    """True if the system file, or a file it builds on (``base = ...``), has a ``[scenario]`` table:
    a file that adds only ``[[events]]`` to a scenario is one (it ran as a plain system: no metrics,
    and the plume's level curve at 0 ppb)."""
    from plumecosim.runtime.system import SystemFileError, read_system_data

    try:
        return "scenario" in read_system_data(path)
    except SystemFileError:
        return False  # load_system reports what is wrong with the file


def recorded_settings(system_text: str) -> dict:
    r"""The ``[scenario]`` table of a run's recorded ``system_file`` text. A scenario built on a base
    file (``base = ...``) records the base's text and its own one after the other, each after a
    ``# base: PATH`` / ``# PATH`` line (:mod:`plumecosim.runtime.system`), which is not one TOML
    document: each part is read and their ``[scenario]`` tables merged, the later part's keys first.

    The ``scenario.<key>`` overrides of its ``# command-line overrides:`` lines come last.

    Examples
    --------
    >>> text = '# base: a.toml\n[scenario]\ntitle = "A"\nx = 1\n# b.toml\n[scenario]\ntitle = "B"\n'
    >>> recorded_settings(text)
    {'title': 'B', 'x': 1}
    >>> recorded_settings('[scenario]\ntitle = "A"\n# command-line overrides: a.b=1 scenario.title="A (x)"\n')
    {'title': 'A (x)'}
    """
    import tomllib

    if not system_text:
        return {}
    settings: dict = {}
    try:
        settings = tomllib.loads(system_text).get("scenario", {})
    except tomllib.TOMLDecodeError:
        for part in re.split(r"^# (?:base: )?\S+\.toml$", system_text, flags=re.MULTILINE):
            try:
                settings.update(tomllib.loads(part).get("scenario", {}))
            except tomllib.TOMLDecodeError:
                continue
    for line in re.findall(r"^# command-line overrides: (.*)$", system_text, flags=re.MULTILINE):
        for key, value in re.findall(r'(?:^| )scenario\.(\w+)=("(?:[^"\\]|\\.)*"|\S+)', line):
            try:
                settings[key] = tomllib.loads(f"v = {value}")["v"]
            except tomllib.TOMLDecodeError:
                settings[key] = value
    return settings
