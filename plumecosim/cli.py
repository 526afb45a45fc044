"""The ``plumecosim`` command line.

Subcommands are registered in :data:`COMMANDS` as ``(name, command)`` pairs, where ``command`` is
any object (typically a module) with ``add_arguments(parser)``, ``main(args) -> int`` and a one-line
help: ``HELP``, else the first line of its docstring. To add one, write such a module and append it here, e.g.
``COMMANDS.append(("verify", plumecosim.verify))``.

Every command takes ``-v/--verbose`` (repeatable: log lines of the package on stderr) and
``-q/--quiet`` (no progress lines, only results and errors); ``args.verbosity`` is their difference.
``plumecosim --version`` prints the version, ``plumecosim --print-completion bash`` (or zsh,
tcsh) a shell completion script; ``python -m plumecosim`` is the same command line.

Exit codes: 0 ok, 1 run failed, 2 bad input or usage, 3 build error. Every known error is a
:class:`~plumecosim.errors.PlumecosimError`; :func:`main` prints it as one line
``plumecosim: error: ...`` on stderr, never a traceback, and exits with its ``exit_code``; any other
exception (a bug) is one line ``plumecosim: internal error: ...`` and exit code 1. ``--debug``
prints the traceback too.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path
from types import SimpleNamespace

from plumecosim.errors import (
    EXIT_BAD_INPUT,
    EXIT_OK,
    EXIT_RUN_FAILED,
    CommandError,
    PlumecosimError,
    Stopped,
    interruption,
)


def _build_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("names", nargs="*", metavar="NAMES", help="models to build (default: all in models/)")
    parser.add_argument("--force", action="store_true", help="rebuild even if nothing changed")


def _build_main(args: argparse.Namespace) -> int:
    from plumecosim.paths import MODELS_DIR
    from plumecosim.toolchain.build import build_all, say_compiling

    results = build_all(
        force=args.force, names=args.names or None, on_compile=say_compiling if args.verbosity >= 0 else None
    )
    if not results:
        wanted = f"named {args.names}" if args.names else "(no model.toml)"
        raise CommandError(f"no model {wanted} in {MODELS_DIR}", EXIT_BAD_INPUT)
    for path, rebuilt in results:
        print(f"{path}: {'built' if rebuilt else 'up to date'}")
    return EXIT_OK


def _run_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "system",
        nargs="?",
        metavar="SYSTEM_OR_SCENARIO",
        help="system or scenario file (TOML); default: the paper's Case 1 (scenarios/paper_case1.toml)",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (results.csv/.nc; for a scenario also figures and metrics.json); "
        "default: a fresh runs/<scenario>-<date-time>",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a parameter (comp.param=value) or experiment key (experiment.stop=30); repeatable",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of every stochastic component (see plumecosim.runtime.seeds); recorded in the results",
    )
    parser.add_argument(
        "--spec", metavar="FILE", help="a spec file (STL requirements) evaluated on the scenario's run"
    )


def _load(path: str, overrides: list):
    from plumecosim.runtime.trial import load_with_overrides

    return load_with_overrides(path, overrides)


def _run_main(args: argparse.Namespace) -> int:
    from plumecosim.mission.scenario_file import default_out_dir, is_scenario
    from plumecosim.paths import DEFAULT_SCENARIO

    args.system = args.system or str(DEFAULT_SCENARIO)
    if not Path(args.system).is_file():
        raise CommandError(f"{args.system}: no such file; expected a system or scenario TOML file")
    args.out = args.out or str(default_out_dir(Path(args.system)))
    if not args.system.endswith(".ssp") and is_scenario(args.system):
        return _run_scenario(args)
    from plumecosim.runtime.master import FixedStepMaster, ProgressBar
    from plumecosim.runtime.outdir import claim
    from plumecosim.runtime.seeds import apply_seed

    system = apply_seed(_load(args.system, args.set), args.seed)
    for note in system.notes:
        print(f"plumecosim: note: {note}", file=sys.stderr)
    observers = [] if args.verbosity < 0 else [ProgressBar(sys.stderr)]
    with claim(args.out) as out:
        result = FixedStepMaster(system, observers=observers, csv=True).run(out, seed=args.seed)
    if not result.ok:
        raise CommandError(f"run failed: {result.error} (results up to then in {args.out})", EXIT_RUN_FAILED)
    print(
        f"{result.status}: {result.steps} steps to t = {result.time[-1]:.6g} s in {result.wall_time:.3g} s; "
        f"results in {result.csv_path} and {result.netcdf_path}" + (f"; {result.note}" if result.note else "")
    )
    return EXIT_OK


def _run_scenario(args: argparse.Namespace) -> int:
    import plumecosim.mission.plume_field  # noqa: F401 (numpy and contourpy: shared with the worker)
    from plumecosim.mission import workers

    workers.start_early("figures", workers.draw_figures_when_asked)  # matplotlib's import beside ours
    try:
        from plumecosim.mission.scenario import format_metrics, run_scenario
        from plumecosim.toolchain.build import build_all, say_compiling

        spec = None
        if args.spec:
            from plumecosim.mission.spec import load_spec

            spec = load_spec(args.spec)
        build_all(on_compile=say_compiling)
        metrics = run_scenario(
            args.system, args.out, args.set, progress=args.verbosity >= 0, seed=args.seed, spec=spec
        )
    finally:
        workers.close_early()
    for note in metrics.get("notes", []):
        print(f"plumecosim: note: {note}", file=sys.stderr)
    out = Path(args.out)
    written = [n for n in ("results.nc", "results.csv") if (out / n).exists()]
    written += ["figures"] if any(out.glob("*.png")) else []
    print(f"{metrics['title']}: {', '.join([*written, 'metrics.json'])} in {args.out}")
    print(format_metrics({k: v for k, v in metrics.items() if k not in ("spec", "notes")}))
    if spec is not None:
        from plumecosim.mission.spec import format_evaluation

        print(format_evaluation(spec, metrics["spec"]))
    if metrics["status"] == "degraded":  # it ran to its end, on held hardware values
        raise CommandError(f"run degraded: {metrics['error']} (results in {args.out})", EXIT_RUN_FAILED)
    if metrics["status"] == "grounded":  # it touched land; the run ended there (records kept)
        raise CommandError(f"run {metrics['error']} (results up to then in {args.out})", EXIT_RUN_FAILED)
    if metrics["status"] == "left_domain":  # it ran to its end, partly outside the plume's box
        raise CommandError(f"run {metrics['error']} (results in {args.out})", EXIT_RUN_FAILED)
    if metrics["status"] != "ok":
        raise CommandError(
            f"run failed: {metrics['error']} (results up to then in {args.out})", EXIT_RUN_FAILED
        )
    return EXIT_OK


def _validate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "system", nargs="?", metavar="SYSTEM", help="system file; default: every FMU in fmus/"
    )
    parser.add_argument(
        "--set", action="append", default=[], metavar="COMP.NAME=VALUE", help="override, as for run"
    )


def _validate_main(args: argparse.Namespace) -> int:
    from fmpy.validation import validate_fmu

    from plumecosim.paths import FMUS_DIR
    from plumecosim.runtime.fmu_vetting import vetting_problems
    from plumecosim.runtime.system import validate_system

    if args.system:
        system = _load_as_run_would(args.system, args.set)
        fmus = sorted({spec.fmu for spec in system.components.values() if spec.fmu is not None})
    else:
        fmus = sorted(FMUS_DIR.glob("*.fmu"))
        if not fmus:
            raise CommandError(f"no FMU in {FMUS_DIR}; run `plumecosim build` first", EXIT_BAD_INPUT)
    problems = 0
    for fmu in fmus:
        found = validate_fmu(str(fmu)) or vetting_problems(fmu)
        problems += len(found)
        print(f"{fmu}: " + ("no problems found" if not found else "; ".join(found)))
    if args.system and not problems:
        for note in validate_system(system):
            print(f"{args.system}: note: {note}")
        found = _validate_trial(args.system, args.set, system)
        found += _validate_domain(args.system, system)
        problems += len(found)
        print(f"{args.system}: " + ("system file is valid" if not found else "; ".join(found)))
    if problems:
        raise CommandError(f"{problems} problem(s) found", EXIT_BAD_INPUT)
    return EXIT_OK


def _load_as_run_would(path: str, overrides: list):
    """The system ``run`` would make of the file: a scenario (a mission) with its checks."""
    from plumecosim.mission.scenario_file import is_scenario

    if path.endswith(".ssp") or not is_scenario(path):
        return _load(path, overrides)
    from plumecosim.mission.scenario import prepare_scenario

    return prepare_scenario(path, "", overrides)


def _validate_domain(path: str, system) -> list[str]:
    """Whether a mission's plume box holds its tracked curve to the stop time
    (:func:`plumecosim.mission.domain.estimate_domain`): a note when the curve reaches the edge
    during the run; the problem when the whole mission must be outside the box."""
    from plumecosim.mission.domain import estimate_domain

    estimate = estimate_domain(system)
    if estimate is not None and estimate.note:
        print(f"{path}: note: {estimate.note}")
    return [estimate.error] if estimate is not None and estimate.error else []


def _validate_trial(path: str, overrides: list, system) -> list[str]:
    """What ``run`` would hit beyond the file itself: every component initialized with the file's
    parameters (in a child process), every variant, the step count and the memory."""
    from plumecosim.runtime.trial import (
        available_memory_bytes,
        check_variants,
        memory_problem,
        record_bytes,
        trial_initialize,
    )

    found = []
    trials = trial_initialize(path, overrides)
    for trial in trials:
        if trial.error:
            found.append(
                trial.error if trial.error.startswith("component '") else f"{trial.name}: {trial.error}"
            )
            continue
        part = f" (estimated from {100 * trial.fraction:.2g} % of it)" if trial.fraction < 1 else ""
        print(
            f"{path}: component {trial.name}: initializes: {trial.memory_bytes / 2**20:.1f} MB, "
            f"{trial.seconds:.3g} s{part}"
        )
    found += check_variants(system)
    records = record_bytes(system)
    print(
        f"{path}: {system.n_steps} steps of {system.step:g} s; records {records / 2**20:.0f} MB "
        f"({len(system.recorded())} signals every {system.record_decimation} steps)"
    )
    needed = records + sum(trial.memory_bytes for trial in trials)
    problem = memory_problem(needed, available_memory_bytes())
    return [*found, problem] if problem else found


def _list_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "kinds", nargs="*", metavar="KIND", help="scenarios, studies, specs or spaces (default: all)"
    )


def _list_main(args: argparse.Namespace) -> int:
    from plumecosim.schema import BUNDLED_FOLDERS, bundled, did_you_mean

    kinds = {**{k: k for k in BUNDLED_FOLDERS}, **{folder: k for k, folder in BUNDLED_FOLDERS.items()}}
    for kind in args.kinds:
        if kind not in kinds:
            raise CommandError(
                f"{kind}: no such kind of file; {did_you_mean(kind, kinds)}"
                f"expected one of {', '.join(BUNDLED_FOLDERS.values())}",
                EXIT_BAD_INPUT,
            )
    wanted = {kinds[k] for k in args.kinds} or set(BUNDLED_FOLDERS)
    for kind, folder in BUNDLED_FOLDERS.items():
        if kind in wanted:
            print(f"{folder}:")
            for name, path in bundled(kind).items():
                print(f"  {name:<26} {_first_line(path)}")
    return EXIT_OK


def _first_line(path: Path) -> str:
    """A bundled file's title: its first comment line."""
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            return line.lstrip("# ").strip()
    return ""


COMMANDS: list[tuple[str, object]] = [
    (
        "build",
        SimpleNamespace(HELP="build the FMUs from models/", add_arguments=_build_arguments, main=_build_main),
    ),
    (
        "run",
        SimpleNamespace(
            HELP="run a scenario (default: the paper's Case 1) or a system file",
            add_arguments=_run_arguments,
            main=_run_main,
        ),
    ),
    (
        "validate",
        SimpleNamespace(
            HELP="validate FMUs (fmpy) and a system file",
            add_arguments=_validate_arguments,
            main=_validate_main,
        ),
    ),
    (
        "list",
        SimpleNamespace(
            HELP="list the bundled scenarios, studies, specs and spaces (any command takes their names)",
            add_arguments=_list_arguments,
            main=_list_main,
        ),
    ),
]


def _lazy(module_name: str, help_text: str, prefix: str = "") -> SimpleNamespace:
    """A subcommand whose module is imported only when its arguments are needed (its functions
    ``<prefix>add_arguments`` and ``<prefix>main``)."""
    import importlib

    def add_arguments(parser: argparse.ArgumentParser) -> None:
        getattr(importlib.import_module(module_name), f"{prefix}add_arguments")(parser)

    def main_(args: argparse.Namespace) -> int:
        return getattr(importlib.import_module(module_name), f"{prefix}main")(args)

    return SimpleNamespace(HELP=help_text, add_arguments=add_arguments, main=main_)


COMMANDS += [
    (
        "verify",
        _lazy("plumecosim.verify.command", "check symbolically that the controller converges for a scenario"),
    ),
    ("sweep", _lazy("plumecosim.studies.command", "run a parameter sweep or Monte Carlo study on Dask")),
    (
        "new",
        _lazy("plumecosim.studies.project", "make a project of one's own: scenario, study, spec and space"),
    ),
    (
        "export",
        _lazy("plumecosim.runtime.export_command", "write a system as an SSP archive or OSP structure"),
    ),
    (
        "info",
        _lazy("plumecosim.runtime.info_command", "show an FMU's variables, units, starts, capabilities"),
    ),
    ("plot", _lazy("plumecosim.studies.plot_command", "redraw every figure of a run or study folder")),
    (
        "check",
        _lazy("plumecosim.studies.search_command", "evaluate a spec's STL requirements on runs", "check_"),
    ),
    (
        "falsify",
        _lazy(
            "plumecosim.studies.search_command",
            "search a scenario space for a spec's counterexamples",
            "falsify_",
        ),
    ),
    (
        "certify",
        _lazy(
            "plumecosim.studies.search_command", "bound the probability a spec holds over a space", "certify_"
        ),
    ),
]


def _add_completion(parser: argparse.ArgumentParser) -> None:
    """``--print-completion {bash,zsh,tcsh}``: the shell completion script (shtab), e.g.
    ``plumecosim --print-completion bash > ~/.local/share/bash-completion/completions/plumecosim``."""
    import shtab

    shtab.add_argument_to(parser, ["--print-completion"])


def make_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    from plumecosim import __version__

    parser = argparse.ArgumentParser(
        prog="plumecosim", description="Co-simulation of ocean plume tracking (FMI 2.0)"
    )
    parser.add_argument("--debug", action="store_true", help="on an error, print its traceback too")
    parser.add_argument("--version", action="version", version=f"plumecosim {__version__}")
    _add_completion(parser)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "-v", "--verbose", action="count", default=0, help="more output (log lines); repeat for debug"
    )
    common.add_argument("-q", "--quiet", action="count", default=0, help="no progress lines")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, command in COMMANDS:
        text = getattr(command, "HELP", None) or (command.__doc__ or name).strip().splitlines()[0]
        p = sub.add_parser(name, help=text, description=text, parents=[common])
        command.add_arguments(p)
        p.set_defaults(command_main=command.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``plumecosim``; returns the exit code (also used by ``sys.exit``)."""
    import logging

    try:
        args = make_parser().parse_args(argv)
    except BrokenPipeError:  # --print-completion into `| head`
        return _reader_gone()
    args.verbosity = args.verbose - args.quiet
    levels = {1: logging.INFO, 2: logging.DEBUG}
    if args.verbosity >= 1:
        logging.basicConfig(
            level=levels[min(args.verbosity, 2)],
            format="plumecosim: %(name)s: %(message)s",
            stream=sys.stderr,
        )
    previous = _stop_on_termination_signals()
    try:
        _check_overrides(args)
        _bundled_by_name(args)
        return int(args.command_main(args))
    except PlumecosimError as error:
        _traceback_if(args.debug)
        print(f"plumecosim: error: {error}", file=sys.stderr)
        return error.exit_code
    except BrokenPipeError as error:
        # the reader of stdout left (`| head`), or another pipe broke (a worker's): then a bug
        return _reader_gone() if _stdout_gone() else _internal_error(error, args.debug)
    except KeyboardInterrupt as stop:
        _traceback_if(args.debug)
        said = str(stop) or f"{args.command}: interrupted ({interruption(stop)})"
        print(f"plumecosim: error: {said}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except Exception as error:  # a bug: one line, the traceback with --debug
        return _internal_error(error, args.debug)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def _internal_error(error: Exception, debug: bool) -> int:
    """A bug: one line, the traceback with --debug."""
    _traceback_if(debug)
    print(
        f"plumecosim: internal error: {type(error).__name__}: {error} (--debug shows the traceback)",
        file=sys.stderr,
    )
    return EXIT_RUN_FAILED


def _stdout_gone() -> bool:
    """True if the reader of stdout has closed it (the write end of its pipe polls as an error)."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
    except (OSError, ValueError, AttributeError):  # not a file (a captured stream)
        return False
    return any(events & (select.POLLERR | select.POLLHUP) for _, events in poller.poll(0))


def _reader_gone() -> int:
    """The reader of the output has gone (``plumecosim list | head -1``): the rest of the output is
    dropped, quietly (Python would print a BrokenPipeError at exit)."""
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return EXIT_OK


def _check_overrides(args: argparse.Namespace) -> None:
    """Parse each ``--set`` once into a typed :class:`~plumecosim.schema.Override` (``args.set``
    becomes their list, for every command).

    Each is KEY=VALUE of printable characters (a newline in it would cut the value):
    ``--set controller.k2 0.5`` (a space for the ``=``) would take 0.5 for the command's file
    argument."""
    from plumecosim.schema import Override

    for name in ("set", "overrides"):
        items = getattr(args, name, None)
        if not items:
            continue
        for item in items:
            control = next((c for c in item if ord(c) < 0x20 or ord(c) == 0x7F), None)
            if control is not None:
                raise CommandError(
                    f"--set {item!r}: control character U+{ord(control):04X} at position "
                    f"{item.index(control)}; expected KEY=VALUE on one line of printable characters",
                    EXIT_BAD_INPUT,
                )
            if "=" not in item:
                raise CommandError(
                    f"--set {item}: no '=' in it; expected KEY=VALUE, e.g. --set {item}=0.5 "
                    "(a value after a space is read as the next argument)",
                    EXIT_BAD_INPUT,
                )
        setattr(args, name, [Override.parse(item) for item in items])


#: Arguments that name a file, and the kind of bundled file a name there stands for
_FILE_ARGUMENTS = {
    "system": "scenario",
    "scenario": "scenario",
    "study": "study",
    "space": "space",
    "spec": "spec",
}


def _bundled_by_name(args: argparse.Namespace) -> None:
    """Each file argument that is no file but a bundled file's name (``plumecosim run paper_case2``)
    replaced by that file's path, of the argument's type."""
    from plumecosim.schema import file_or_bundled

    for name, kind in _FILE_ARGUMENTS.items():
        given = getattr(args, name, None)
        if isinstance(given, str | Path) and not str(given).endswith(".ssp"):
            setattr(args, name, type(given)(file_or_bundled(given, kind)))


#: Signals a command stops on as on Ctrl-C: a batch scheduler's or Dask's SIGTERM, a hang-up
TERMINATION_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


def _stop_on_termination_signals() -> dict:
    """Have SIGTERM and SIGHUP raise :class:`~plumecosim.errors.Stopped` (a KeyboardInterrupt: every
    command ends on it as on Ctrl-C); returns the handlers before, for :func:`main` to put back.
    Nothing in a thread other than the main one (Python lets only that one set handlers)."""
    import threading

    def stop(number: int, frame) -> None:
        raise Stopped(signal.Signals(number).name)

    if threading.current_thread() is not threading.main_thread():
        return {}
    return {number: signal.signal(number, stop) for number in TERMINATION_SIGNALS}


def _traceback_if(debug: bool) -> None:
    if debug:
        import traceback

        traceback.print_exc()


if __name__ == "__main__":
    sys.exit(main())
