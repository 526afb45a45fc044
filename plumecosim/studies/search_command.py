"""``plumecosim check``, ``falsify`` and ``certify``: specs on runs, searches and certificates over spaces."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from pathlib import Path

from plumecosim.errors import EXIT_OK, EXIT_RUN_FAILED, CommandError, interruption


def check_add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``plumecosim check RUN... --spec FILE [--json]``."""
    parser.add_argument("runs", nargs="+", type=Path, metavar="RUN", help="run folders (or results.nc files)")
    parser.add_argument("--spec", type=Path, required=True, help="spec file (TOML, STL requirements)")
    parser.add_argument("--json", action="store_true", help="print the evaluations as JSON")


def check_main(args: argparse.Namespace) -> int:
    """Each run's robustness per requirement; exit 1 if a run violates the spec."""
    from plumecosim.mission.spec import evaluate_run_folder, format_evaluation, load_spec
    from plumecosim.runtime import json_output

    spec = load_spec(args.spec)
    results = {}
    for run in args.runs:
        results[str(run)] = evaluate_run_folder(spec, run)
        if not args.json:
            print(f"{run}: {format_evaluation(spec, results[str(run)])}")
    if args.json:
        print(json_output.dumps(results, indent=1))
    return EXIT_OK if all(r["holds"] for r in results.values()) else EXIT_RUN_FAILED


def _space_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("space", type=Path, help="space file (TOML): the scenario, the spec and the ranges")
    parser.add_argument("--out", type=Path, required=True, help="output folder (the same folder resumes)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a fixed override after the space's own, e.g. controller=robust; repeatable",
    )
    from plumecosim.studies.command import add_cluster_arguments

    add_cluster_arguments(parser)


def _cluster(args: argparse.Namespace) -> dict:
    """The cluster options checked (:func:`~plumecosim.studies.execution.check_cluster_arguments`), as
    keyword arguments of ``falsify`` and ``certify``."""
    from plumecosim.studies.execution import check_cluster_arguments

    _positive("--workers", args.workers)
    check_cluster_arguments(args.scheduler, args.scheduler_file, args.dashboard, args.workers)
    return {
        "scheduler": args.scheduler,
        "scheduler_file": args.scheduler_file,
        "workers": args.workers,
        "dashboard": args.dashboard,
    }


def _shown(overrides) -> str:
    """The fixed overrides of a space as the summary line shows them."""
    return " ".join(o.text for o in overrides) or "as the scenario is"


def _positive(name: str, value: int | None) -> None:
    if value is not None and value < 1:
        raise CommandError(f"{name}: expected a positive integer, got {value}")


@contextlib.contextmanager
def _resumable(out: Path) -> Iterator[None]:
    """Ctrl-C: one line saying how many evaluations are kept and that the same command resumes."""
    try:
        yield
    except KeyboardInterrupt as stop:
        log = out / "evaluations.jsonl"
        count = len(log.read_text().splitlines()) if log.is_file() else 0
        raise CommandError(
            f"interrupted ({interruption(stop)}): {count} evaluations kept in {log}; "
            "the same command resumes the search",
            EXIT_RUN_FAILED,
        ) from None


def falsify_add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``plumecosim falsify SPACE --out DIR [--budget N]``."""
    _space_arguments(parser)
    parser.add_argument("--budget", type=int, default=200, help="evaluations (default 200)")
    parser.add_argument("--population", type=int, help="CMA-ES population (default 4 + 3 ln(dimensions))")
    parser.add_argument("--show", type=int, default=10, help="counterexamples listed (all are written)")
    parser.add_argument("--requirement", help="minimise this requirement's robustness (default: the spec's)")


def falsify_main(args: argparse.Namespace) -> int:
    """Search the space for the lowest robustness; print the table of counterexamples."""
    from plumecosim.runtime.outdir import claim
    from plumecosim.studies.search import falsify, print_progress
    from plumecosim.studies.space import load_space

    _positive("--budget", args.budget)
    _positive("--population", args.population)
    cluster = _cluster(args)
    space = load_space(args.space, args.set)
    with claim(args.out, clean=False), _resumable(args.out):
        report = falsify(
            space,
            args.out,
            args.budget,
            population=args.population,
            **cluster,
            progress=print_progress if args.verbosity >= 0 else None,
            requirement=args.requirement,
        )
    first = report["first_counterexample"]
    print(
        f"falsify {space.name} ({_shown(space.overrides)}): "
        f"{report['evaluations']} evaluations, {report['counterexamples_found']} violate "
        f"{args.requirement or space.spec.stem}"
        + (f", the first at evaluation {first}" if first else "")
        + f"; least robustness {report['best']['robustness']:.4g}"
    )
    for row in report["counterexamples"][: max(args.show, 0)]:
        print(f"  {row['robustness']:>10.4g}  {row['class']:<13s} {row['violated']:<32s} {row['command']}")
    print(f"results in {args.out}: falsification.json, counterexamples.csv, robustness.png")
    return EXIT_OK


def certify_add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``plumecosim certify SPACE --out DIR [--runs N] [--confidence C] [--target P]``."""
    _space_arguments(parser)
    parser.add_argument("--runs", type=int, default=300, help="worlds drawn at most (default 300)")
    parser.add_argument(
        "--confidence", type=float, default=0.95, help="confidence of the bound (default 0.95)"
    )
    parser.add_argument("--target", type=float, default=0.95, help="probability to certify (default 0.95)")
    parser.add_argument(
        "--batch", type=int, help="worlds between two looks at the bound (default 8 per worker)"
    )
    parser.add_argument("--no-early-stop", action="store_true", help="run all the worlds")


def certify_main(args: argparse.Namespace) -> int:
    """Draw worlds, state the Clopper-Pearson bound; exit 1 unless it is certified."""
    from plumecosim.runtime.outdir import claim
    from plumecosim.studies.search import certify, print_progress
    from plumecosim.studies.space import load_space

    _positive("--runs", args.runs)
    _positive("--batch", args.batch)
    for name in ("confidence", "target"):
        if not 0.0 < getattr(args, name) < 1.0:
            raise CommandError(f"--{name}: expected a probability in (0, 1), got {getattr(args, name)}")
    cluster = _cluster(args)
    space = load_space(args.space, args.set)
    with claim(args.out, clean=False), _resumable(args.out):
        report = certify(
            space,
            args.out,
            args.runs,
            confidence=args.confidence,
            target=args.target,
            batch=args.batch,
            **cluster,
            progress=print_progress if args.verbosity >= 0 else None,
            early_stop=not args.no_early_stop,
        )
    print(
        f"certify {space.name} ({_shown(space.overrides)}): the spec "
        f"{space.spec.stem} holds in {report['holds']} of {report['runs']} worlds; "
        f"P(holds) >= {report['lower_bound']:.4f} at {100 * report['confidence']:g} % confidence "
        f"(Clopper-Pearson, {report['looks']} look(s)); target {report['target']:g}: {report['decision']}"
    )
    for kind, entry in sorted(report["by_class"].items()):
        print(f"  {kind:<13s} {entry['holds']} of {entry['runs']} hold")
    print(f"results in {args.out}: certificate.json, failures.csv, failures/ (reproducing scenarios)")
    return EXIT_OK if report["decision"] == "certified" else EXIT_RUN_FAILED
