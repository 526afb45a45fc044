"""Writes docs/verification.md: falsification and certificates of the shipped specs over the shipped
spaces, for the paper's law, the robust and the integrity controllers, from the runs this script makes.

Every figure of that page comes from here (``python scripts/verification_report.py [--runs 300]``,
about 15-30 minutes on 2 cores); the run folders stay in ``runs/verification/`` (resumable: the
same command reuses their evaluations; ``--keep-falsifications`` reads back every falsification whose
folder has its ``falsification.json`` and runs the others); the counterexamples the page shows are
copied into ``docs/counterexamples/``, so that its commands run from a clone.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import time
from collections.abc import Callable
from datetime import date
from pathlib import Path

from plumecosim.runtime import json_output
from plumecosim.schema import ConfigError
from plumecosim.studies.search import LOG, certify, falsify, print_progress, read_log
from plumecosim.studies.space import load_space

ROOT = Path(__file__).resolve().parent.parent
#: the counterexamples the page shows, as reproducing scenario files committed with it
COUNTEREXAMPLES = ROOT / "docs" / "counterexamples"
CONTROLLERS = {"paper law": [], "robust (law_variant 2)": ["controller=robust"]}
#: what the "what it says" column calls a long mission (s), a high level (ppb), a far start (m) and
#: heavy noise (ppb; the filter is told 0.5)
LONG_MISSION_S, HIGH_C0_PPB, FAR_START_M, HEAVY_NOISE_PPB = 600.0, 70.0, 30.0, 2.0
HEADER = (
    "| class | robustness | violated | c0 (ppb) | noise (ppb) | start (m from the raft) | mission (s) | "
    "what it says | reproduce |"
)


def _rows(report: dict, limit: int, folder: Path, run_folder: Path, space) -> list[str]:
    """The table rows of a search's first ``limit`` counterexamples, each copied into ``folder``
    (committed with the page, FMU paths relative to it) with the command that reproduces it; the
    "what it says" column from the row, its requirements and drawn values in ``run_folder``'s log.

    A world is written again from its draw in the log and the scenario as it is now (the file the
    search wrote is used only when the log lacks it): a search read back may predate a change of the
    scenario's connections, and its own file no longer loads."""
    from plumecosim.mission.spec import load_spec
    from plumecosim.runtime.system import apply_overrides, load_system, with_events
    from plumecosim.studies.space import write_scenario

    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    requirements = {r.name: r for r in load_spec(report["spec"]).requirements}
    logged = read_log(run_folder / LOG)
    rows = []
    for row in report["counterexamples"][:limit]:
        source = Path(row["command"].split()[2])
        destination = folder / source.name
        spec = Path(row["command"].split("--spec ")[1].split()[0])
        command = f"plumecosim run {destination.relative_to(ROOT)} --spec {spec.resolve().relative_to(ROOT)}"
        header = [line[2:] for line in source.read_text().splitlines() if line.startswith("# ")]
        header = [_relative(line) for line in header if not line.startswith("Reproduce:")]
        entry = logged.get(row["index"], {})
        if "u" in entry:
            point = space.decode(entry["u"])
            if not _same(point.values, entry["values"]):
                raise SystemExit(
                    f"{run_folder}: world {row['index']} was drawn from another {space.path.name} "
                    "than the one now; run the search again (without --keep-falsifications)"
                )
            base = apply_overrides(load_system(space.scenario), list(point.overrides))
            system = with_events(base, list(point.events))
        else:
            system = load_system(source)
        write_scenario(system, destination, "\n".join([*header, f"Reproduce: {command}"]))
        says = _says(row, entry, requirements)
        rows.append(
            f"| {row['class']} | {row['robustness']:.3g} | {row['violated']} | {_number(row['c0_ppb'])} | "
            f"{_number(row['noise_ppb'])} | {_number(row['start_distance_m'])} | "
            f"{_number(row['mission_s'])} | {says} | `{command}` |"
        )
    return rows


def _same(a, b) -> bool:
    """Two drawn values (or tables, lists of them) alike to rounding."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float | int) and isinstance(b, float | int) and not isinstance(a, bool):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def _says(row: dict, logged: dict, requirements: dict) -> str:
    """A short reading of a counterexample row: how each violated requirement fails (a requirement
    from the lock at -inf: the run never locked), then what sets its world apart (a sensor fault,
    a long mission, a high c0, a far start, heavy untold noise)."""
    violated = row["violated"].split()
    if violated == ["run", "failed"]:
        broken = ["the run failed"]
    else:
        broken, values = [], logged.get("requirements", {})
        for name in violated:
            value, requirement = values.get(name), requirements.get(name)
            if value is None or requirement is None:
                broken.append(f"breaks {name}")
            elif value == -math.inf and requirement.start == "lock":
                broken.insert(0, f"never locks ({name})")
            elif value == -math.inf:
                broken.append(f"breaks {name} (no window)")
            else:
                unit = f" {requirement.unit}" if requirement.unit not in ("", "1") else ""
                broken.append(f"breaks {name} by {_short(-value)}{unit}")
    drawn = logged.get("values", {})
    world = []
    if row["class"] != "no fault":
        start = drawn.get("fault_start_s")
        world.append(
            f"{row['class']} sensor fault" + (f" at {start:.0f} s" if isinstance(start, float) else "")
        )
    if isinstance(row["mission_s"], float) and row["mission_s"] > LONG_MISSION_S:
        world.append(f"long mission ({row['mission_s']:.0f} s)")
    if isinstance(row["c0_ppb"], float) and row["c0_ppb"] > HIGH_C0_PPB:
        world.append(f"high c0 ({row['c0_ppb']:.0f} ppb)")
    if isinstance(row["start_distance_m"], float) and row["start_distance_m"] > FAR_START_M:
        world.append(f"far start ({row['start_distance_m']:.0f} m)")
    if isinstance(row["noise_ppb"], float) and row["noise_ppb"] > HEAVY_NOISE_PPB:
        world.append(f"heavy noise ({row['noise_ppb']:.1f} ppb)")
    if not world:  # what it is not, among the quantities the space draws
        bounds = [
            ("mission_s", f"mission <= {LONG_MISSION_S:g} s"),
            ("c0_ppb", f"c0 <= {HIGH_C0_PPB:g} ppb"),
            ("start_distance_m", f"start <= {FAR_START_M:g} m"),
            ("noise_ppb", f"noise <= {HEAVY_NOISE_PPB:g} ppb"),
        ]
        world = ["no fault", *(text for key, text in bounds if isinstance(row[key], float))]
    return ", ".join(broken) + " — " + ", ".join(world)


def _short(value: float) -> str:
    """A margin in two significant digits, without an exponent."""
    return f"{value:.0f}" if abs(value) >= 10 else f"{value:.2g}"


def _relative(line: str) -> str:
    return line.replace(str(ROOT) + "/", "")


def _number(value) -> str:
    """A drawn value in three significant digits (a whole number from 1000 on, not 1.2e+03)."""
    if isinstance(value, float):
        return f"{value:.0f}" if abs(value) >= 1000 else f"{value:.3g}"
    return str(value)


def _fresh(run: Callable[[], dict], folder: Path) -> dict:
    """``run()`` in ``folder``; a folder of evaluations made with other files is this script's own:
    it is emptied and the search made again."""
    try:
        return run()
    except ConfigError:
        shutil.rmtree(folder)
        return run()


def _falsified(space, folder: Path, budget: int, requirement: str | None, reuse: bool) -> dict:
    """The falsification in ``folder``: with ``reuse``, read from its ``falsification.json`` if the
    folder holds this search (:func:`_current`; then ``read_back`` is the file's date), else run (a
    folder of another search is emptied first, :func:`_fresh`)."""
    if reuse and (folder / "falsification.json").is_file() and _current(space, folder):
        report = json_output.loads((folder / "falsification.json").read_text())
        report["read_back"] = date.fromtimestamp((folder / "falsification.json").stat().st_mtime)
        return report
    return _fresh(
        lambda: falsify(space, folder, budget, progress=print_progress, requirement=requirement), folder
    )


def _current(space, folder: Path) -> bool:
    """Whether ``folder``'s ``search.json`` says it holds a falsification of ``space`` as it is now:
    the same space and spec files, the same overrides, the same scenario files and FMUs
    (:func:`~plumecosim.studies.search.claim_search`). A folder of an older space or older FMUs is
    not read back: its worlds are not the space's now, and its scenario files may no longer load."""
    from plumecosim.studies.search import claim_search
    from plumecosim.studies.warm import study_bundle

    if not (folder / "search.json").is_file():
        return False
    files = study_bundle(space.scenario, "plumecosim.mission.scenario:run_scenario")["key"]
    try:
        claim_search(space, folder, "falsify", files)
    except ConfigError as error:
        print(f"not read back: {error}", file=sys.stderr)
        return False
    return True


def _provenance(report: dict, folder: Path) -> str:
    """A sentence saying that a falsification was read back from its folder, and when it was made."""
    if "read_back" not in report:
        return ""
    return (
        f" (Read back from `{_shown_path(folder)}/falsification.json`, made on {report['read_back']} "
        "with the same space, spec, overrides, scenario files and FMUs.)"
    )


def _shown_path(path: Path) -> Path:
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def _wide_falsification(
    out: Path,
    name: str,
    overrides: list[str],
    label: str,
    budget: int,
    reuse: bool,
    *,
    requirement: str | None = None,
) -> list[str]:
    """The section of one falsification of the wide space: its summary, table and figure."""
    space = load_space(ROOT / "spaces" / "wide.toml", overrides)
    report = _falsified(space, out / name, budget, requirement, reuse)
    shutil.copy(out / name / "robustness.png", ROOT / "docs" / "img" / f"{name}.png")
    target = f"requirement `{requirement}`" if requirement else "the whole spec"
    sets = "".join(f" --set {o}" for o in overrides)
    return [
        f"## The wide space, the {label}, `specs/wide_tracking.toml`: {target}",
        "",
        f"`plumecosim falsify spaces/wide.toml{sets} --budget {report['evaluations']}"
        + (f" --requirement {requirement}" if requirement else "")
        + f"`: {report['counterexamples_found']} of {report['evaluations']} evaluations violate it; "
        f"the first at evaluation {report['first_counterexample']}; "
        f"least robustness {report['best']['robustness']:.3g}; "
        f"the workers' efficiency {report['efficiency']:.2f}.{_provenance(report, out / name)} "
        "The worst of each class first:",
        "",
        HEADER,
        "|---|---|---|---|---|---|---|---|---|",
        *_rows(report, 10, COUNTEREXAMPLES / name, out / name, space),
        "",
        f"![robustness over the evaluations](img/{name}.png)",
        "",
    ]


def _seed(source: Path, folder: Path) -> None:
    """Start ``folder`` (emptied) with the evaluations of ``source``, a certificate of the same space,
    spec, overrides and files on the same draws: the fixed-sample certificate does not run those
    worlds again (:func:`~plumecosim.studies.search.claim_search` refuses the folder if they differ,
    and each logged world is reused only where its draw is the same)."""
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    if (source / "search.json").is_file():
        shutil.copy(source / "search.json", folder / "search.json")
    (folder / LOG).write_text("".join(json_output.dumps(e) + "\n" for e in read_log(source / LOG).values()))


def _holding(folder: Path, runs: int) -> set[int]:
    """The worlds among the first ``runs`` of a certificate's folder where the spec holds."""
    return {
        i
        for i, e in read_log(folder / LOG).items()
        if i < runs and e["status"] == "done" and e["robustness"] > 0
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=300, help="worlds per early-stopping certificate at most")
    parser.add_argument(
        "--fixed-runs", type=int, default=40, help="worlds of each fixed-sample certificate (the same draws)"
    )
    parser.add_argument("--budget", type=int, default=200, help="evaluations per falsification")
    parser.add_argument(
        "--integrity-budget",
        type=int,
        default=100,
        help="evaluations of the integrity controller's falsification",
    )
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "verification")
    parser.add_argument(
        "--keep-falsifications",
        action="store_true",
        help="read back each falsification whose folder has its falsification.json (the others run); "
        "certify again",
    )
    args = parser.parse_args()
    started = time.perf_counter()
    out, images = args.out, ROOT / "docs" / "img"
    lines = [
        "# Verification on the co-simulation: falsification and certificates",
        "",
        f"Generated by `python scripts/verification_report.py` on {date.today()} (run folders in "
        f"`{_shown_path(out)}`). Specs: `specs/`; spaces: `spaces/`. "
        "Every row's command reproduces its world (the files are in `docs/counterexamples/`). "
        f'"What it says" is generated from the row: how each violated requirement fails ("never locks": '
        "the requirement counts from the lock, which never came), then what sets the world apart (a "
        f"sensor fault, a mission over {LONG_MISSION_S:g} s, c0 over {HIGH_C0_PPB:g} ppb, a start over "
        f"{FAR_START_M:g} m from the raft, noise over {HEAVY_NOISE_PPB:g} ppb that the filter is not told).",
        "",
    ]
    case1 = load_space(ROOT / "spaces" / "case1.toml")
    report = _falsified(case1, out / "falsify_case1_paper", 50, None, args.keep_falsifications)
    shutil.copy(out / "falsify_case1_paper" / "robustness.png", images / "falsify_case1_paper.png")
    lines += [
        "## Case 1, the paper's law, `specs/paper_tracking.toml`",
        "",
        f"`plumecosim falsify spaces/case1.toml --budget 50`: {report['counterexamples_found']} of "
        f"{report['evaluations']} evaluations violate the spec; the first at evaluation "
        f"{report['first_counterexample']}; least robustness {report['best']['robustness']:.3g} "
        f"(violated: {', '.join(report['best']['violated'])})."
        + _provenance(report, out / "falsify_case1_paper"),
        "",
        HEADER,
        "|---|---|---|---|---|---|---|---|---|",
        *_rows(report, 5, COUNTEREXAMPLES / "falsify_case1_paper", out / "falsify_case1_paper", case1),
        "",
        "![robustness over the evaluations](img/falsify_case1_paper.png)",
        "",
    ]
    for requirement in (None, "holds_after_lock"):
        name = "falsify_wide_robust" + (f"_{requirement}" if requirement else "")
        lines += _wide_falsification(
            out,
            name,
            ["controller=robust"],
            "robust controller",
            args.budget,
            args.keep_falsifications,
            requirement=requirement,
        )
    lines += _wide_falsification(
        out,
        "falsify_wide_integrity",
        ["controller=integrity"],
        "integrity controller",
        args.integrity_budget,
        args.keep_falsifications,
    )
    wide_path = ROOT / "spaces" / "wide.toml"
    lines += [
        "## Certificates over the wide space, `specs/wide_tracking.toml`",
        "",
        f"`plumecosim certify spaces/wide.toml [--set controller=robust] --runs {args.runs}`: the same draws "
        "for every controller (the space's seed); a one-sided Clopper-Pearson bound at 95 % confidence, "
        "split over the planned looks (Bonferroni); it stops once the bound is decided against the "
        "target 0.95.",
        "",
        "| controller | worlds run | the spec holds in | P(holds) lower bound | upper bound | confidence | "
        "decision | by class (holds / runs) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    from plumecosim.runtime.system import load_system

    controllers = dict(CONTROLLERS)
    if "integrity" in load_system(load_space(wide_path).scenario).variants.get("controller", {}):
        controllers["integrity (law_variant 3)"] = ["controller=integrity"]
    fixed = []
    for label, overrides in controllers.items():
        space = load_space(wide_path, overrides)
        name = "certify_wide_" + (overrides[0].partition("=")[2] if overrides else "paper")
        if (out / name).exists():
            shutil.rmtree(out / name)  # certified again: the controllers may have changed
        report = certify(space, out / name, args.runs, progress=print_progress)
        lines.append(
            f"| {label} | {report['runs']} | {report['holds']} | {report['lower_bound']:.3f} | "
            f"{report['upper_bound']:.3f} | {100 * report['confidence']:g} % ({report['looks']} looks) | "
            f"{report['decision']} | {_classes(report)} |"
        )
        fixed.append((label, space, name))
    lines += [
        "",
        f"### Fixed samples: {args.fixed_runs} worlds, the same draws for every controller",
        "",
        f"`plumecosim certify spaces/wide.toml [--set controller=...] --runs {args.fixed_runs} "
        f"--no-early-stop`: every controller runs the same {args.fixed_runs} worlds (the early-stopping "
        "certificates' first worlds among them, not run again); one look, "
        "so the whole 95 % confidence goes to one Clopper-Pearson bound.",
        "",
        "| controller | worlds run | the spec holds in | P(holds) lower bound | upper bound | decision | "
        "by class (holds / runs) | worlds where it holds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    holding = {}
    for label, space, name in fixed:
        folder = out / f"certify_fixed_wide_{name.removeprefix('certify_wide_')}"
        _seed(out / name, folder)
        report = _fresh(
            lambda space=space, folder=folder: certify(
                space, folder, args.fixed_runs, progress=print_progress, early_stop=False
            ),
            folder,
        )
        holding[label] = _holding(folder, report["runs"])
        lines.append(
            f"| {label} | {report['runs']} | {report['holds']} | {report['lower_bound']:.3f} | "
            f"{report['upper_bound']:.3f} | {report['decision']} | {_classes(report)} | "
            f"{', '.join(map(str, sorted(holding[label]))) or 'none'} |"
        )
    labels = list(holding)
    pairs = [
        f"{a} holds where {b} does not in {len(holding[a] - holding[b])}, "
        f"the reverse in {len(holding[b] - holding[a])}"
        for i, a in enumerate(labels)
        for b in labels[i + 1 :]
    ]
    lines += ["", "On the same worlds: " + "; ".join(pairs) + ".", ""]
    (ROOT / "docs" / "verification.md").write_text("\n".join(lines))
    print(ROOT / "docs" / "verification.md", f"in {time.perf_counter() - started:.0f} s", file=sys.stderr)


def _classes(report: dict) -> str:
    return ", ".join(f"{k} {v['holds']}/{v['runs']}" for k, v in sorted(report["by_class"].items()))


if __name__ == "__main__":
    main()
