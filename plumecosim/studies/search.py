"""Falsification and statistical certificates of a spec over a scenario space, on the co-simulation.

Both run the space's worlds (:class:`~plumecosim.studies.space.Point`) as runs of the scenario on the
warm Dask workers that ``sweep`` uses (:func:`~plumecosim.studies.warm.run_in_warm_process`), each
run evaluating the spec in its worker and sending back only its metrics and robustness. Every
evaluation is one line of ``evaluations.jsonl`` in the output folder, written as it comes back: the
same command on the same folder resumes where it stopped.

* :func:`falsify` minimises the spec's robustness over the space's unit cube with CMA-ES (``cma``).
  CMA-ES because the robustness of a co-simulation is a black box, non-smooth and partly discrete
  (a fault kind, a mode switch): CMA-ES needs no gradient, uses only the ranking of the values (so
  a run that never locks, robustness ``-inf``, ranks last without a made-up number), and asks for a
  whole generation at once, which is one batch for the workers. Its seed makes a search, and its
  resumption, repeatable.
* :func:`certify` draws independent worlds from the space and states the Clopper-Pearson lower bound
  on the probability that the spec holds; it checks after each batch and stops once the bound is
  decided (at or above the target, or its upper bound below it), with the confidence split over
  the planned looks (Bonferroni), so the stated confidence holds whichever look stops it.

Every violating world is written as a scenario file that ``plumecosim run`` reproduces.
"""

from __future__ import annotations

import json
import math
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from plumecosim.runtime import json_output
from plumecosim.studies.execution import Eta
from plumecosim.studies.space import Point, Space, write_scenario

LOG = "evaluations.jsonl"
#: what CMA-ES is told for a run whose robustness is -inf or that failed: below any finite value
_WORST = -1e9


@dataclass(frozen=True)
class Evaluation:
    """One evaluated world: its index, the point, the run's status, the spec's robustness and the
    run's calibration floor (m, :func:`~plumecosim.mission.metrics.calibration_floor`; NaN if unknown)."""

    index: int
    point: Point
    status: str
    robustness: float
    requirements: dict[str, float]
    runner_time: float
    error: str = ""
    calibration_floor: float = math.nan

    def violated(self) -> list[str]:
        """The requirements that do not hold (all, for a failed run)."""
        if self.status != "done":
            return ["run failed"]
        return [name for name, value in self.requirements.items() if not value > 0]

    def as_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "u": list(self.point.u),
            "values": self.point.values,
            "events": list(self.point.events),
            "status": self.status,
            "robustness": self.robustness,
            "requirements": self.requirements,
            "runner_time": self.runner_time,
            "error": self.error,
            "calibration_floor_m": self.calibration_floor,
        }


class Evaluator:
    """Runs worlds of a space on Dask workers and logs each result (``evaluations.jsonl``)."""

    def __init__(self, space: Space, out_dir: Path, client, kind: str):
        from plumecosim.studies.warm import study_bundle

        bundle = study_bundle(space.scenario, "plumecosim.mission.scenario:run_scenario")
        claim_search(space, out_dir, kind, bundle["key"])
        self.space, self.out_dir, self.client = space, out_dir, client
        self.bundle = client.scatter(bundle)
        self.spec = (str(space.spec), space.spec.read_text())
        self.logged = read_log(out_dir / LOG)
        self.started = time.perf_counter()
        self.busy = 0.0  # runner time of this session's runs, s
        self.count = 0
        self.eta = Eta()  # the time left, from this session's runs

    def evaluate(self, points: list[Point], first_index: int) -> list[Evaluation]:
        """The worlds' evaluations (from the log where there, else run now), in order."""
        from distributed import as_completed

        from plumecosim.studies.warm import run_in_warm_process

        results: dict[int, Evaluation] = {}
        futures = {}
        for offset, point in enumerate(points):
            index = first_index + offset
            if index in self.logged and np.allclose(self.logged[index]["u"], point.u, atol=1e-12):
                results[index] = _from_log(self.logged[index], point)
                continue
            future = self.client.submit(
                run_in_warm_process,
                self.bundle,
                list(point.overrides),
                [],
                self.space.time_limit,
                str(self.space.scenario),
                list(point.events),
                self.spec,
                False,
                key=f"world-{index}-{uuid.uuid4().hex[:8]}",
                pure=False,
            )
            futures[future] = (index, point)
        with open(self.out_dir / LOG, "a") as log:
            for future in as_completed(futures):
                index, point = futures.pop(future)
                if future.status == "finished":
                    result = future.result()
                    self.eta.finished(result.get("elapsed"))
                    evaluation = _from_result(index, point, result)
                else:
                    error = future.exception()
                    evaluation = Evaluation(index, point, "failed", -math.inf, {}, math.nan, f"{error}")
                future.release()
                results[index] = evaluation
                log.write(json_output.dumps(evaluation.as_json()) + "\n")
                log.flush()
                self.count += 1
                if math.isfinite(evaluation.runner_time):
                    self.busy += evaluation.runner_time
        return [results[first_index + i] for i in range(len(points))]

    def eta_text(self, start: int, stop: int, prefix: str = ", eta ") -> str:
        """The time left (:class:`~plumecosim.studies.execution.Eta`) for the worlds ``start`` to
        ``stop - 1`` (those a previous session logged are not run again), or "" before the first
        run of this session."""
        return self.eta.text(sum(i not in self.logged for i in range(start, stop)), prefix=prefix)

    def efficiency(self, workers: int) -> float:
        """This session's runner time over wall time x workers."""
        wall = time.perf_counter() - self.started
        return self.busy / (wall * workers) if wall > 0 else math.nan


def claim_search(space: Space, out_dir: Path, kind: str, files: str = "") -> None:
    """Mark ``out_dir`` as the folder of this search (``search.json``: the kind, the space's and the
    spec's text, the fixed overrides as :meth:`~plumecosim.schema.Override.to_json` tables, ``files``
    the digest of the scenario's files and FMUs), or check that it already is: evaluations made with
    other FMUs are not resumed.

    The overrides are the same when their keys and typed values are, in order (``controller=robust``
    and ``controller="robust"`` are the same; ``a.k=1`` and ``a.k=1.0`` are not: the runs differ).

    Raises
    ------
    ConfigError
        If the folder holds the evaluations of another search, or was written by a version that
        stored the overrides as texts (it cannot be told whether their values are the same).
    """
    import hashlib

    from plumecosim.schema import ConfigError

    identity = {
        "kind": kind,
        "space": str(space.path),
        "overrides": [o.to_json() for o in space.overrides],
        "digest": hashlib.sha256(space.path.read_bytes() + space.spec.read_bytes()).hexdigest()[:16],
        "files": files,
    }
    marker = out_dir / "search.json"
    if not marker.is_file():
        marker.write_text(json_output.dumps(identity, indent=1) + "\n")
        return
    found = json_output.loads(marker.read_text())
    stored = found.get("overrides", [])
    if not all(isinstance(o, dict) and {"key", "value"} <= set(o) for o in stored):
        raise ConfigError(
            f"{marker}: written by an older plumecosim (its overrides are KEY=VALUE texts, not typed "
            "values), so its evaluations cannot be resumed; expected a new folder for this search"
        )
    same = {k: v for k, v in found.items() if k != "overrides"} == {
        k: v for k, v in identity.items() if k != "overrides"
    } and _override_values(stored) == _override_values(identity["overrides"])
    if not same:
        changed = "its scenario's files or FMUs have changed since" if found.get("files") != files else ""
        shown = [o.get("text") or f"{o['key']}={o['value']!r}" for o in stored]
        raise ConfigError(
            f"{out_dir}: holds the evaluations of another search ({found['kind']} of {found['space']} "
            f"with {shown}{'; ' + changed if changed else ''}); expected a new folder, "
            "or the same command on the same files to resume it"
        )


def _override_values(overrides: list[dict[str, Any]]) -> str:
    """What makes two lists of overrides the same search: their keys and values in order, as JSON (an
    int and a float of the same number differ, as do their runs; a NaN equals a NaN)."""
    return json_output.dumps([[o["key"], o["value"]] for o in overrides])


def _from_result(index: int, point: Point, result: dict[str, Any]) -> Evaluation:
    spec = result.get("metrics", {}).get("spec")
    if result.get("status") != "done" or not spec:
        error = result.get("error") or "no spec evaluation"
        return Evaluation(index, point, result.get("status", "failed"), -math.inf, {}, math.nan, error)
    requirements = {name: float(entry["robustness"]) for name, entry in spec["requirements"].items()}
    return Evaluation(
        index,
        point,
        "done",
        float(spec["robustness"]),
        requirements,
        float(result.get("runner_time", math.nan)),
        calibration_floor=_number(result["metrics"].get("calibration_floor_m")),
    )


def _number(value: Any) -> float:
    """``value`` as a float; NaN for a missing one (None: a NaN as logged)."""
    return math.nan if value is None else float(value)


def _from_log(entry: dict[str, Any], point: Point) -> Evaluation:
    return Evaluation(
        entry["index"],
        point,
        entry["status"],
        float(entry["robustness"]),
        {k: float(v) for k, v in entry["requirements"].items()},
        _number(entry["runner_time"]),
        entry.get("error", ""),
        _number(entry.get("calibration_floor_m")),
    )


def read_log(path: Path) -> dict[int, dict[str, Any]]:
    """A search's evaluations by index, as logged in ``path`` (``LOG`` in its folder; none when there
    is no log; a line cut by a kill is ignored; a world that never locked reads back as -inf)."""
    logged: dict[int, dict[str, Any]] = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                entry = json_output.loads(line)  # a world that never locked logged -inf
            except json.JSONDecodeError:
                continue
            logged[int(entry["index"])] = entry
    return logged


def _workers_of(client) -> int:
    return max(1, len(client.scheduler_info()["workers"]))


# ---------------------------------------------------------------------------------- falsification


def falsify(
    space: Space,
    out_dir: str | Path,
    budget: int,
    population: int | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
    requirement: str | None = None,
    scheduler_file: str | Path | None = None,
    dashboard: bool = False,
) -> dict[str, Any]:
    """Search ``space`` for the lowest robustness of its spec (or of one ``requirement`` of it)
    within ``budget`` evaluations. ``scheduler``, ``scheduler_file``, ``workers`` and ``dashboard``
    say where the runs go (:func:`~plumecosim.studies.execution.dask_client`); ``progress`` is given
    a line after each generation (with the time left) and the dashboard's link first.

    Writes ``evaluations.jsonl``, ``falsification.json`` (the best found, the counterexamples),
    ``counterexamples.csv``, ``robustness.png`` and every counterexample as a scenario file in
    ``counterexamples/`` (the worst of each class and violated requirements first in the table).

    Returns
    -------
    dict
        ``evaluations``, ``best`` (index, robustness, values), ``first_counterexample`` (the
        evaluation count at the first negative robustness, or None), ``counterexamples`` (rows),
        ``efficiency``.
    """
    import cma

    from plumecosim.mission.spec import load_spec

    names = [r.name for r in load_spec(space.spec).requirements]
    if requirement is not None and requirement not in names:
        from plumecosim.schema import ConfigError, did_you_mean

        raise ConfigError(
            f"--requirement {requirement}: not in {space.spec}; {did_you_mean(requirement, names)}"
            f"expected one of {', '.join(names)}"
        )
    objective = _objective_of(requirement)
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    dimensions = len(space.dimensions)
    population = population or 4 + int(3 * math.log(dimensions))
    options = {"bounds": [0.0, 1.0], "popsize": population, "seed": space.seed + 1, "verbose": -9}
    strategy = cma.CMAEvolutionStrategy([0.5] * dimensions, 0.3, options)
    evaluations: list[Evaluation] = []
    from plumecosim.studies.execution import dask_client

    with dask_client(
        scheduler, workers, population, scheduler_file, dashboard, _say(progress, dashboard)
    ) as client:
        evaluator = Evaluator(space, out_dir, client, "falsify")
        while len(evaluations) < budget:
            asked = strategy.ask()
            batch = [space.decode(u) for u in asked[: budget - len(evaluations)]]
            done = evaluator.evaluate(batch, len(evaluations))
            evaluations += done
            if len(done) == len(asked):
                strategy.tell(asked, [objective(e) for e in done])
            if progress is not None:
                best = min(evaluations, key=objective)
                progress(
                    f"falsify {space.name}: {len(evaluations)}/{budget} evaluations, "
                    f"least robustness {_shown(objective(best))} (evaluation {best.index})"
                    + evaluator.eta_text(len(evaluations), budget)
                )
        efficiency = evaluator.efficiency(_workers_of(client))
    return _falsification_report(space, out_dir, evaluations, efficiency, objective, requirement)


def _objective(evaluation: Evaluation) -> float:
    return evaluation.robustness if math.isfinite(evaluation.robustness) else _WORST


def _shown(value: float) -> str:
    """A robustness for the console: the stand-in of a run that never locked or failed as -inf."""
    return "-inf" if value <= _WORST else f"{value:.4g}"


def _objective_of(requirement: str | None) -> Callable[[Evaluation], float]:
    """What the search minimises: the spec's robustness, or one requirement's."""
    if requirement is None:
        return _objective

    def objective(evaluation: Evaluation) -> float:
        value = evaluation.requirements.get(requirement, -math.inf)
        return value if math.isfinite(value) else _WORST

    return objective


def _falsification_report(
    space: Space,
    out_dir: Path,
    evaluations: list[Evaluation],
    efficiency: float,
    objective: Callable[[Evaluation], float],
    requirement: str | None,
) -> dict[str, Any]:
    order = sorted(evaluations, key=objective)
    violating = [e for e in order if not objective(e) > 0]
    first = next((i + 1 for i, e in enumerate(evaluations) if not objective(e) > 0), None)
    rows = _write_counterexamples(space, out_dir / "counterexamples", _distinct(violating))
    best = order[0]
    report = {
        "space": str(space.path),
        "spec": str(space.spec),
        "overrides": [o.text for o in space.overrides],
        "requirement": requirement or "the whole spec",
        "evaluations": len(evaluations),
        "first_counterexample": first,
        "counterexamples_found": len(violating),
        "best": {
            "index": best.index,
            "robustness": best.robustness,
            "violated": best.violated(),
            "values": best.point.values,
        },
        "counterexamples": rows,
        "efficiency": efficiency,
    }
    (out_dir / "falsification.json").write_text(json_output.dumps(report, indent=1) + "\n")
    _write_rows(out_dir / "counterexamples.csv", rows)
    title = f"falsify {space.name}: {space.spec.stem}" + (f", {requirement}" if requirement else "")
    _plot_robustness(out_dir / "robustness.png", [objective(e) for e in evaluations], title)
    return report


def _distinct(evaluations: list[Evaluation]) -> list[Evaluation]:
    """The worst of each (class, violated requirements) first, then the rest, in robustness order."""
    seen, first, rest = set(), [], []
    for e in evaluations:
        kind = (e.point.fault_class(), tuple(e.violated()))
        (rest if kind in seen else first).append(e)
        seen.add(kind)
    return first + rest


# ------------------------------------------------------------------------------------ certificates


def clopper_pearson(successes: int, runs: int, confidence: float) -> tuple[float, float]:
    """One-sided Clopper-Pearson bounds ``(lower, upper)`` on a success probability, each at
    ``confidence``.

    >>> round(clopper_pearson(59, 59, 0.95)[0], 4)  # 59 of 59: the classic 0.95 at 95 %
    0.9505
    """
    from scipy.stats import beta

    alpha = 1.0 - confidence
    lower = 0.0 if successes == 0 else float(beta.ppf(alpha, successes, runs - successes + 1))
    upper = 1.0 if successes == runs else float(beta.ppf(1.0 - alpha, successes + 1, runs - successes))
    return lower, upper


def certify(
    space: Space,
    out_dir: str | Path,
    runs: int,
    confidence: float = 0.95,
    target: float = 0.95,
    batch: int | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
    early_stop: bool = True,
    scheduler_file: str | Path | None = None,
    dashboard: bool = False,
) -> dict[str, Any]:
    """Draw up to ``runs`` independent worlds of ``space`` and bound the probability that its spec
    holds; stop early once the lower bound reaches ``target`` or the upper bound falls below it.

    Writes ``evaluations.jsonl``, ``certificate.json`` and each failing world as a scenario file in
    ``failures/``. A run that fails counts as a world where the spec does not hold. The cluster
    options and ``progress`` are those of :func:`falsify` (the time left is "at most" with
    ``early_stop``: the bound may be decided sooner).

    Returns
    -------
    dict
        ``runs`` (evaluated), ``holds`` (count), ``confidence``, ``lower_bound``, ``upper_bound``,
        ``target``, ``decision`` ("certified", "refuted" or "undecided"), ``by_class`` (fault class ->
        runs, holds), ``failures`` (rows), ``efficiency``.
    """
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    points = space.sample(runs)
    evaluations: list[Evaluation] = []
    decision = "undecided"
    from plumecosim.studies.execution import dask_client

    with dask_client(
        scheduler, workers, runs, scheduler_file, dashboard, _say(progress, dashboard)
    ) as client:
        n_workers = _workers_of(client)
        batch = batch or 8 * n_workers
        looks = math.ceil(runs / batch) if early_stop else 1
        per_look = 1.0 - (1.0 - confidence) / looks
        evaluator = Evaluator(space, out_dir, client, "certify")
        while len(evaluations) < runs:
            chunk = [space.decode(u) for u in points[len(evaluations) : len(evaluations) + batch]]
            evaluations += evaluator.evaluate(chunk, len(evaluations))
            holds = sum(e.robustness > 0 for e in evaluations)
            lower, upper = clopper_pearson(holds, len(evaluations), per_look)
            if progress is not None:
                progress(
                    f"certify {space.name}: {holds} of {len(evaluations)} hold; "
                    f"P(spec) in [{lower:.3f}, {upper:.3f}] at {confidence:g} (target {target:g})"
                    + evaluator.eta_text(len(evaluations), runs, ", eta at most " if early_stop else ", eta ")
                )
            if early_stop and (lower >= target or upper < target):
                break
        efficiency = evaluator.efficiency(n_workers)
    holds = sum(e.robustness > 0 for e in evaluations)
    lower, upper = clopper_pearson(holds, len(evaluations), per_look)
    if lower >= target:
        decision = "certified"
    elif upper < target:
        decision = "refuted"
    by_class: dict[str, dict[str, int]] = {}
    for e in evaluations:
        entry = by_class.setdefault(e.point.fault_class(), {"runs": 0, "holds": 0})
        entry["runs"] += 1
        entry["holds"] += int(e.robustness > 0)
    failing = sorted((e for e in evaluations if not e.robustness > 0), key=_objective)
    rows = _write_counterexamples(space, out_dir / "failures", failing)
    report = {
        "space": str(space.path),
        "spec": str(space.spec),
        "overrides": [o.text for o in space.overrides],
        "runs": len(evaluations),
        "planned_runs": runs,
        "holds": holds,
        "failed_runs": sum(e.status != "done" for e in evaluations),
        "confidence": confidence,
        "looks": looks,
        "lower_bound": lower,
        "upper_bound": upper,
        "target": target,
        "decision": decision,
        "by_class": by_class,
        "failures": rows,
        "efficiency": efficiency,
    }
    (out_dir / "certificate.json").write_text(json_output.dumps(report, indent=1) + "\n")
    _write_rows(out_dir / "failures.csv", rows)
    return report


# ------------------------------------------------------------------------------------- the outputs


def _write_counterexamples(space: Space, folder: Path, evaluations: list[Evaluation]) -> list[dict[str, Any]]:
    """Each evaluation as a reproducing scenario file in ``folder``; one table row each."""
    from plumecosim.runtime.system import apply_overrides, load_system, with_events

    folder.mkdir(parents=True, exist_ok=True)
    base = load_system(space.scenario)
    rows = []
    for e in evaluations:
        path = folder / f"world_{e.index:05d}.toml"
        system = with_events(apply_overrides(base, list(e.point.overrides)), list(e.point.events))
        header = (
            f"World {e.index} of space {space.name} ({space.path}), spec {space.spec.stem}:\n"
            f"robustness {e.robustness:.6g}; violated: {', '.join(e.violated()) or 'none'}.\n"
            f"Reproduce: plumecosim run {path} --spec {space.spec}\n"
            f"Drawn: {json_output.dumps(e.point.values)}"
        )
        write_scenario(system, path, header)
        rows.append(
            {
                "index": e.index,
                "class": e.point.fault_class(),
                "robustness": e.robustness,
                "violated": " ".join(e.violated()),
                "c0_ppb": e.point.values.get("controller.c0", ""),
                "noise_ppb": e.point.values.get("sensor.noise_std", ""),
                "start_distance_m": e.point.values.get("start_distance_m", ""),
                "mission_s": e.point.values.get("experiment.stop", ""),
                "calibration_floor_m": e.calibration_floor,
                "command": f"plumecosim run {path} --spec {space.spec}",
            }
        )
    return rows


def _write_rows(path: Path, rows: list[dict[str, Any]]) -> None:
    import csv

    with open(path, "w", newline="") as handle:
        if rows:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)


def _plot_robustness(path: Path, objectives: list[float], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = np.array(objectives)
    shown = np.where(values <= _WORST, np.nan, values)
    figure, axes = plt.subplots(figsize=(7, 3.5))
    index = np.arange(1, len(values) + 1)
    axes.plot(index, shown, ".", ms=4, label="evaluation")
    axes.plot(index, np.minimum.accumulate(np.nan_to_num(shown, nan=np.inf)), "-", label="least so far")
    lost = values <= _WORST
    if lost.any():
        axes.plot(
            index[lost],
            np.full(lost.sum(), np.nanmin(shown) if np.isfinite(shown).any() else -1),
            "x",
            color="tab:red",
            label="never locked / run failed",
        )
    axes.axhline(0.0, color="k", lw=0.8)
    axes.set(xlabel="evaluation", ylabel="robustness of the spec", title=title)
    axes.legend(loc="best", fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _say(progress: Callable[[str], None] | None, dashboard: bool) -> Callable[[str], None] | None:
    """Where the dashboard's link goes: to ``progress``, or to stderr when it was asked for."""
    return progress or (print_progress if dashboard else None)


def print_progress(line: str) -> None:
    """A progress line on stderr."""
    print(line, file=sys.stderr, flush=True)
