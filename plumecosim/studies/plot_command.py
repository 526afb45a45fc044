"""``plumecosim plot DIR``: redraw every figure of a run folder or a study folder from its files."""

from __future__ import annotations

import argparse
from pathlib import Path

from plumecosim.errors import EXIT_OK, CommandError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``plumecosim plot DIR``."""
    parser.add_argument(
        "folder", type=Path, metavar="DIR", help="a run folder (results.nc) or a study folder"
    )


def main(args: argparse.Namespace) -> int:
    """Redraw the figures of ``args.folder``; print the written files."""
    folder = args.folder
    if (folder / "results.nc").is_file():
        from plumecosim.mission.scenario import redraw_figures

        paths = redraw_figures(folder)
    elif (folder / "manifest.json").is_file():
        from plumecosim.studies.execution import read_manifest
        from plumecosim.studies.study_file import load_study
        from plumecosim.studies.summary import write_summary

        study_file = Path(read_manifest(folder)["study"]["file"])
        if not study_file.is_file():
            raise CommandError(f"{folder}: manifest.json names study file {study_file}, which does not exist")
        paths = write_summary(load_study(study_file), folder)
    else:
        raise CommandError(f"{folder}: neither a run folder (results.nc) nor a study folder (manifest.json)")
    for path in paths:
        print(path)
    return EXIT_OK
