"""``plumecosim verify SCENARIO``: the command line of verify."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from plumecosim.errors import EXIT_OK, EXIT_RUN_FAILED, Interrupted, interruption
from plumecosim.runtime import json_output


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``plumecosim verify SCENARIO [--set comp.param=value ...] [--json] [--strict]
    [--out DIR]``."""
    parser.add_argument(
        "scenario",
        type=Path,
        help="scenario file, or a TOML/JSON verify config (its [verify] table or the whole file)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="COMP.PARAM=VALUE",
        help="override a parameter as `plumecosim run --set` does (controller.k2=0.5)",
    )
    parser.add_argument("--json", action="store_true", help="print the results as JSON on stdout")
    parser.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 also when a check is NOT COVERED (its model omits a feature the scenario has); "
        "a failed check always exits 1",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("verify_out"), help="folder for report.md, JSON, PNGs"
    )


def main(args: argparse.Namespace) -> int:
    """Run verify for parsed ``args``; exit status 1 when a check fails, and with ``--strict`` when a
    check is NOT COVERED (:mod:`plumecosim.verify.coverage`). A bad file or override raises a
    :class:`~plumecosim.errors.PlumecosimError` naming it."""
    from plumecosim.runtime.outdir import check_out_dir
    from plumecosim.verify.config import load_config
    from plumecosim.verify.run import run_verify

    last = ["before its first check"]  # where an interruption found it

    def say(line: str) -> None:
        last[0] = (
            "in " + line.removesuffix(" ...") if line.endswith(" ...") else "after " + line.split(":")[0]
        )
        if not quiet:
            print(f"plumecosim: verify: {line}", file=sys.stderr, flush=True)

    quiet = getattr(args, "verbosity", 0) < 0
    config = load_config(args.scenario, args.set)
    check_out_dir(args.out)  # before the checks, not after them
    try:
        results = run_verify(config, args.out, progress=say)
    except KeyboardInterrupt as stop:
        raise Interrupted(
            f"verify: interrupted ({interruption(stop)}) {last[0]}; verify.json is not written "
            "(a new verify runs every check again)"
        ) from None
    from plumecosim.verify.coverage import summary

    if args.json:
        print(json_output.dumps(results, indent=1))
    else:
        print(f"verify: {summary(results)}; report in {args.out / 'report.md'}")
    failed = bool(results["failed"]) or (args.strict and bool(results["not_covered"]))
    return EXIT_RUN_FAILED if failed else EXIT_OK
