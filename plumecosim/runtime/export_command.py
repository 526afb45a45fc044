"""``plumecosim export SYSTEM --ssp FILE.ssp | --osp DIR``: a system for other masters (SSP 1.0, OSP).

Prints what it wrote, the fmpy call that runs the SSP archive with its parameters, and on stderr a
note for each thing the other masters run differently (the scheme, fmpy's master), once written."""

from __future__ import annotations

import argparse

from plumecosim.errors import EXIT_OK, CommandError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The command's arguments."""
    parser.add_argument("system", metavar="SYSTEM", help="system file (.toml) or SSP archive (.ssp)")
    parser.add_argument("--ssp", metavar="FILE.ssp", help="write an SSP 1.0 archive")
    parser.add_argument("--osp", metavar="DIR", help="write an OSP system structure with the FMUs")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a value")


def main(args: argparse.Namespace) -> int:
    """Write the requested exports; returns the exit code."""
    import dataclasses
    import sys
    from pathlib import Path

    from plumecosim.runtime.outdir import check_out_dir, check_out_file
    from plumecosim.runtime.ssp import (
        SCENARIO_NAME,
        fmpy_command,
        fmpy_notes,
        load_ssp,
        scenario_json,
        scheme_note,
        write_osp,
        write_ssp,
    )
    from plumecosim.runtime.system import apply_overrides, load_system

    if not (args.ssp or args.osp):
        raise CommandError("export: nothing to write; expected --ssp FILE.ssp and/or --osp DIR")
    if args.ssp:
        check_out_file(args.ssp)
    if args.osp:
        check_out_dir(args.osp)
    system = load_ssp(args.system) if str(args.system).endswith(".ssp") else load_system(args.system)
    if args.set:
        system = apply_overrides(system, args.set)
    if args.osp:
        scenario_json(system)  # events the OSP export cannot write are refused before anything is written
    if args.ssp:
        if system.events:
            print(
                f"plumecosim: note: the SSP archive leaves out the {len(system.events)} [[events]] "
                "(SSP 1.0 has none; --osp writes them as a libcosim scenario)",
                file=sys.stderr,
            )
        print(f"SSP archive: {write_ssp(dataclasses.replace(system, events=()), args.ssp)}")
        print(f"fmpy (it applies no SSP parameter binding itself): {fmpy_command(system, args.ssp)}")
    if args.osp:
        print(f"OSP system structure: {write_osp(system, args.osp)}")
        if system.events:
            print(f"libcosim scenario ({len(system.events)} events): {Path(args.osp) / SCENARIO_NAME}")
    # what the other masters run differently, once everything is written
    notes = [scheme_note(system, ssp=bool(args.ssp), osp=bool(args.osp))]
    notes += fmpy_notes(system) if args.ssp else []
    for note in filter(None, notes):
        print(f"plumecosim: note: {note}", file=sys.stderr)
    return EXIT_OK
