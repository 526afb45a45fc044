"""Studies at scale: parameter sweeps and Monte Carlo replicates of a scenario, run on Dask.

A study file (TOML) names a scenario, a runner and the parameters to vary;
:func:`~plumecosim.studies.study_file.load_study`
expands it into runs (:mod:`~plumecosim.studies.study_file`),
:func:`~plumecosim.studies.execution.run_study` executes the runs that are not finished yet as Dask
tasks (in a warm process per worker, :mod:`~plumecosim.studies.warm`, killed at the study's time
limit), and
:func:`~plumecosim.studies.summary.write_summary` collects their metrics into an xarray Dataset, a
CSV and plots.

Output folder layout::

    DIR/manifest.json      every run: parameters, overrides, seed, status, error, timing, command
    DIR/runs/<key>/        one folder per run (written in a temp folder, then renamed)
        result.json        status, error, timing and the metrics returned by the runner
        metrics.json       the runner's metrics
        results.nc         (default runner) the recorded signals; more if [study] keep asks
    DIR/summary.nc         collected metrics over the varied parameters
    DIR/summary.csv        one row per run
    DIR/plots/*.png        summary plots

The runner contract is ``runner(scenario_path, out_dir, overrides) -> dict`` where overrides are
strings ``"component.parameter=value"``; see ``docs/studies.md`` for the study-file format.

Modules: :mod:`~plumecosim.studies.study_file`, :mod:`~plumecosim.studies.execution`,
:mod:`~plumecosim.studies.warm`, :mod:`~plumecosim.studies.summary`, :mod:`~plumecosim.studies.plots`,
:mod:`~plumecosim.studies.command`.

May import: every layer but :mod:`plumecosim.cli` (it runs scenarios of :mod:`plumecosim.mission`
and draws bounds of :mod:`plumecosim.verify`).
"""
