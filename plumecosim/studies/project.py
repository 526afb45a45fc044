"""``plumecosim new DIR [--from SCENARIO]``: a project of one's own, made from the bundled files.

The folder gets the scenario (and the files it is based on), a study (``study.toml``, the bundled
``case1_gains``), a spec (``spec.toml``, ``paper_tracking``) and a space (``space.toml``, ``case1``),
each naming the others by their new names. The package's FMUs are named by their bare names
(``fmu = "USV.fmu"``), which a system file resolves to the built FMUs
(:func:`~plumecosim.paths.fmu_file`): the folder works wherever it is moved.
"""

from __future__ import annotations

import argparse
import re
import tomllib
from pathlib import Path

from plumecosim.paths import is_package_fmu
from plumecosim.schema import ConfigError, bundled, file_or_bundled

#: what a project starts from besides its scenario: new name -> (kind, bundled name)
STARTERS = {
    "study.toml": ("study", "case1_gains"),
    "spec.toml": ("spec", "paper_tracking"),
    "space.toml": ("space", "case1"),
}


def new_project(folder: str | Path, scenario: str = "paper_case1") -> list[Path]:
    """Write a project into ``folder`` (new or empty) from the bundled ``scenario``; returns its files.

    Raises
    ------
    ConfigError
        If the folder holds files already, or the scenario is no bundled one.
    """
    folder = Path(folder)
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        raise ConfigError(
            f"{folder}: exists and is not an empty folder; expected a new folder for the project"
        )
    chain, source = [], file_or_bundled(scenario, "scenario")
    while True:
        chain.append(source)
        base = tomllib.loads(source.read_text()).get("base")
        if not isinstance(base, str):
            break
        source = (source.parent / base).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for path in chain:
        text = re.sub(r'^(base\s*=\s*)"([^"]*)"', _base_name, path.read_text(), flags=re.M)
        text = re.sub(r'^(fmu\s*=\s*)"([^"]+)"', lambda m, p=path: _bare(m, p.parent), text, flags=re.M)
        written.append(folder / path.name)
        written[-1].write_text(text)
    names = {"scenario": chain[0].name, "spec": "spec.toml"}
    for name, (kind, starter) in STARTERS.items():
        text = bundled(kind)[starter].read_text()
        for key, value in names.items():
            text = re.sub(rf'^{key}\s*=\s*"[^"]*"', f'{key} = "{value}"', text, flags=re.M)
        written.append(folder / name)
        written[-1].write_text(text)
    return written


def _base_name(match: re.Match) -> str:
    """A ``base = "..."`` line naming the base file beside it (the project holds the chain)."""
    return f'{match.group(1)}"{Path(match.group(2)).name}"'


def _bare(match: re.Match, folder: Path) -> str:
    """An ``fmu = "..."`` line with a package FMU's bare name (others as they are)."""
    given = match.group(2)
    return (
        f'{match.group(1)}"{Path(given).name}"'
        if is_package_fmu((folder / given).resolve())
        else match.group(0)
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("folder", type=Path, help="the project's folder (new or empty)")
    parser.add_argument(
        "--from", dest="scenario", default="paper_case1", help="a bundled scenario (`plumecosim list`)"
    )


def main(args: argparse.Namespace) -> int:
    written = new_project(args.folder, args.scenario)
    for path in written:
        print(path)
    folder, out = args.folder, args.folder / "runs"
    print(
        f"next: plumecosim run {written[0]}; plumecosim sweep {folder / 'study.toml'} --out {out / 'study'}; "
        f"plumecosim falsify {folder / 'space.toml'} --out {out / 'falsify'}"
    )
    return 0
