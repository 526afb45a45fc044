"""What a run would hit, found before it: ``plumecosim validate``'s trial of a system.

:func:`trial_initialize` loads the system (with its overrides) in a child process, sets every
component up with the file's parameters and initializes it, so that the models' own parameter checks
(``fmi2ExitInitializationMode``) speak, and measures the memory each one maps. A model whose
initialization runs in slices (the plume's spin-up) is checked and allocated by its first slice and
timed on its second; the rest is estimated, not run. A crash or an out-of-memory kill of the child
is reported, not suffered. :func:`check_variants` loads each ``[variants.*]`` option;
:func:`memory_problem` compares the run's estimate with the memory available.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time as wall_clock
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from plumecosim.errors import PlumecosimError
from plumecosim.schema import Override, as_overrides

#: A run whose estimated memory exceeds this fraction of the available memory is refused
MEMORY_FRACTION = 0.8


@dataclass
class ComponentTrial:
    """What initializing one component showed.

    Attributes
    ----------
    name : str
        Component name.
    error : str
        The initialization's error (empty: none).
    memory_bytes : int
        Memory the component mapped (its library, set-up and initialization), bytes.
    fraction : float
        Fraction of the initialization that ran (1: all of it).
    seconds : float
        Wall time of the whole initialization, s (estimated from one slice when ``fraction < 1``).
    """

    name: str
    error: str = ""
    memory_bytes: int = 0
    fraction: float = 1.0
    seconds: float = 0.0


def _mapped_bytes() -> int:
    """Virtual memory of this process, bytes: an allocation counts whole (resident pages would
    leave out the parts of a zeroed field not touched yet)."""
    return int(Path("/proc/self/statm").read_text().split()[0]) * resource.getpagesize()


def load_with_overrides(path: str | Path, overrides: Sequence[Override | str] = ()):
    """A system file (TOML) or SSP archive, with its overrides (:class:`~plumecosim.schema.Override`
    or ``--set`` strings) applied."""
    from plumecosim.runtime.ssp import load_ssp
    from plumecosim.runtime.system import apply_overrides, load_system

    system = load_ssp(path) if str(path).endswith(".ssp") else load_system(path)
    return apply_overrides(system, overrides) if overrides else system


def _trial_component(name: str, component, system) -> ComponentTrial:
    from plumecosim.runtime.components import FMUComponent

    trial = ComponentTrial(name)
    before = _mapped_bytes()
    started = wall_clock.perf_counter()
    try:
        component.setup(system.start, system.stop, system.components[name].parameters)
        component.enter_initialization()
        if isinstance(component, FMUComponent):
            trial.fraction, trial.seconds = component.initialize_partly()
        else:
            component.exit_initialization()
            trial.seconds = wall_clock.perf_counter() - started
    except PlumecosimError as error:
        trial.error = str(error)
    finally:
        trial.memory_bytes = max(0, _mapped_bytes() - before)
        component.free()
    return trial


def _child_main(path: str, overrides: str) -> int:
    """In the child: one JSON line per component on stdout; ``overrides`` is the JSON list of the
    overrides' :meth:`~plumecosim.schema.Override.to_json` (their values keep their types)."""
    system = load_with_overrides(path, as_overrides(json.loads(overrides)))
    for name, component in system.make_components().items():
        print(json.dumps(_trial_component(name, component, system).__dict__), flush=True)
    return 0


def trial_initialize(
    path: str | Path, overrides: Sequence[Override | str] = (), timeout: float = 300.0
) -> list[ComponentTrial]:
    """Set up and initialize every component of the system file in a child process.

    Returns
    -------
    list of ComponentTrial
        One per component, in the file's order; a component whose trial killed the child (a crash,
        out of memory) has an ``error`` saying so and the later ones are not tried.
    """
    typed = json.dumps([o.to_json() for o in as_overrides(overrides)])
    command = [sys.executable, "-m", "plumecosim.runtime.trial", str(path), typed]
    try:
        child = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return [ComponentTrial("(all)", f"initializing the components took over {timeout:g} s")]
    trials = [
        ComponentTrial(**json.loads(line)) for line in child.stdout.splitlines() if line.startswith("{")
    ]
    if child.returncode != 0:
        lines = child.stderr.strip().splitlines()
        reason = lines[-1] if lines else f"exit code {child.returncode}"
        if child.returncode < 0:
            reason = f"killed by signal {-child.returncode} (out of memory, or a crash in an FMU)"
        trials.append(
            ComponentTrial("(next component)", f"initializing it in a child process failed: {reason}")
        )
    return trials


def check_variants(system) -> list[str]:
    """The problems of the system's ``[variants.<component>.<name>]`` options: each is applied with
    ``--set <component>=<name>`` and its components made (Python classes imported, FMUs read)."""
    from plumecosim.runtime.system import apply_overrides

    problems = []
    for component, options in system.variants.items():
        for option in options:
            try:
                swap = Override(component, option, "validate: each variant")
                apply_overrides(system, [swap]).make_components()
            except (PlumecosimError, ValueError) as error:
                problems.append(f"variant {component}={option}: {error}")
    return problems


def available_memory_bytes() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo``, bytes (None where there is none)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def record_bytes(system) -> int:
    """Memory of the run's records (the recorder keeps every recorded row), bytes."""
    rows = system.n_steps // system.record_decimation + 1
    return rows * (len(system.recorded()) + 1) * 8


def memory_problem(needed: int, available: int | None) -> str:
    """A problem if ``needed`` bytes exceed :data:`MEMORY_FRACTION` of ``available`` (else "").

    Examples
    --------
    >>> memory_problem(10 * 2**30, 4 * 2**30)
    'the run needs about 10240 MB of memory but 4096 MB are available; expected at most 80 % of it'
    >>> memory_problem(1 * 2**20, 4 * 2**30)
    ''
    """
    if available is None or needed <= MEMORY_FRACTION * available:
        return ""
    return (
        f"the run needs about {needed / 2**20:.0f} MB of memory but {available / 2**20:.0f} MB are "
        f"available; expected at most {100 * MEMORY_FRACTION:.0f} % of it"
    )


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1], sys.argv[2]))
