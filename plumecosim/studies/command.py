"""``plumecosim sweep STUDY --out DIR``: the command line of studies."""

from __future__ import annotations

import argparse
from pathlib import Path

from plumecosim.errors import EXIT_OK, EXIT_RUN_FAILED, CommandError, interruption

HELP = "run a parameter sweep or Monte Carlo study of a scenario on Dask"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``plumecosim sweep``."""
    parser.add_argument("study", type=Path, help="study file (TOML)")
    parser.add_argument("--out", type=Path, required=True, help="output folder (re-use it to resume)")
    add_cluster_arguments(parser)
    parser.add_argument("--retry-failed", action="store_true", help="run failed and timed-out runs again")
    parser.add_argument("--max-runs", type=int, help="execute at most this many runs in this session")


def add_cluster_arguments(parser: argparse.ArgumentParser) -> None:
    """Where the runs go, for ``sweep``, ``falsify`` and ``certify``: a local cluster (default), a
    scheduler's address or the file it wrote, and the local cluster's dashboard."""
    parser.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://10.0.0.1:8786")
    parser.add_argument(
        "--scheduler-file",
        type=Path,
        metavar="FILE",
        help="the file an existing scheduler wrote (dask-jobqueue, dask-mpi, "
        "dask scheduler --scheduler-file); instead of --scheduler",
    )
    parser.add_argument("--workers", type=int, help="worker processes of the local cluster (default: cores)")
    parser.add_argument(
        "--dashboard",
        action="store_true",
        help="start the local cluster's dashboard on a free port and print its link "
        "(needs bokeh; an external scheduler's link is printed if it has one)",
    )


def main(args: argparse.Namespace) -> int:
    """``plumecosim sweep``: run the study, write the summary; 1 if any run failed. A bad study file or
    argument raises a :class:`~plumecosim.errors.PlumecosimError` naming it."""
    from plumecosim.runtime.outdir import claim
    from plumecosim.studies.execution import check_cluster_arguments, run_study
    from plumecosim.studies.study_file import load_study
    from plumecosim.studies.summary import write_summary

    study = load_study(args.study)
    _check_first_run(study, args.study)
    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers: expected a positive integer, got {args.workers}")
    if args.max_runs is not None and args.max_runs < 1:
        raise CommandError(f"--max-runs: expected a positive integer, got {args.max_runs}")
    check_cluster_arguments(args.scheduler, args.scheduler_file, args.dashboard, args.workers)
    with claim(args.out, clean=False):  # one session per study folder (it resumes the last one's)
        _check_folder_is_the_studys(study, args.out)
        try:
            outcome = run_study(
                study,
                args.out,
                scheduler=args.scheduler,
                workers=args.workers,
                retry_failed=args.retry_failed,
                max_runs=args.max_runs,
                progress=getattr(args, "verbosity", 0) >= 0,
                scheduler_file=args.scheduler_file,
                dashboard=args.dashboard,
            )
        except KeyboardInterrupt as stop:
            from plumecosim.studies.execution import read_manifest

            runs = read_manifest(args.out)["runs"].values()
            done = sum(entry["status"] == "done" for entry in runs)
            raise CommandError(
                f"interrupted ({interruption(stop)}): {done} of {len(runs)} runs done in {args.out}; "
                "the same command resumes the others",
                EXIT_RUN_FAILED,
            ) from None
        try:
            for path in write_summary(study, args.out):
                print(path)
        except KeyboardInterrupt as stop:
            raise CommandError(
                f"interrupted ({interruption(stop)}) while the summary was written: the runs are in "
                f"{args.out}; the same command writes the summary again",
                EXIT_RUN_FAILED,
            ) from None
    if outcome.failed or outcome.timeout:
        _say_first_failure(args.out, outcome.failed + outcome.timeout)
        return EXIT_RUN_FAILED
    return EXIT_OK


def _check_folder_is_the_studys(study, out: Path) -> None:
    """A study folder belongs to the study file that made it: only that file resumes it."""
    from plumecosim.studies.execution import read_manifest

    try:
        made_by = read_manifest(out)["study"].get("file")
    except (OSError, ValueError) as error:
        where = out / "manifest.json"
        raise CommandError(f"{where}: cannot be read ({error}); expected a study's manifest") from None
    if made_by and Path(made_by).resolve() != study.path:
        raise CommandError(
            f"{out}: the study folder of {made_by}, not of {study.path}; "
            "expected that study file (to resume it) or another --out"
        )


def _check_first_run(study, path: Path) -> None:
    """The study's first run's overrides applied to its scenario here, before any run is dispatched:
    a misspelled parameter fails at once, in one line (it failed every run on the workers)."""
    from plumecosim.runtime.system import SystemFileError, apply_overrides, load_system
    from plumecosim.studies.study_file import DEFAULT_RUNNER

    if study.runner != DEFAULT_RUNNER or not study.runs:
        return
    try:
        apply_overrides(load_system(study.scenario), list(study.runs[0].overrides))
    except SystemFileError as error:
        raise CommandError(f"{path}: its first run: {error}") from None


def _say_first_failure(out: Path, count: int) -> None:
    """One line on stderr: how many runs failed or timed out, and the first one's reason."""
    import sys

    from plumecosim.studies.execution import read_manifest

    runs = read_manifest(out)["runs"]
    key, entry = next((k, e) for k, e in runs.items() if e["status"] in ("failed", "timeout"))
    reason = entry.get("error") or entry["status"]
    print(
        f"plumecosim: {count} run(s) failed or timed out; the first ({key}): {reason} "
        f"(all in {out / 'manifest.json'})",
        file=sys.stderr,
    )
