"""A small, cheap, real runner for study tests: a sampled PD loop on a double integrator.

The plant ``x'' = u`` under ``u = -k1 x - k2 x'`` is stepped with explicit Euler at ``h``:
``z[n+1] = A z[n]``, ``A = [[1, h], [-k1 h, 1 - k2 h]]``. By Jury's test it is stable iff
``k1 h < k2 < 2/h + k1 h / 2`` (for k1 > 0); :func:`k2_upper_bound` is the upper edge.

Overrides understood (``osc.<name>=value``): ``k1``, ``k2`` (gains), ``h`` (step, s),
``steps``, ``seed`` (initial-condition noise), ``sleep`` (s of waiting, to emulate work),
``cpu`` (s of busy CPU work), ``fail_k1`` (raise when k1 equals it), ``report_k1`` (return
``status = "failed"`` when k1 equals it, as ``run_scenario`` does), ``hang_k1`` (sleep forever
when k1 equals it), ``crash_k1`` (kill the process with SIGSEGV when k1 equals it), ``report_pid``
(1: return the process id as the metric ``pid``).
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np

DEFAULTS = {"k1": 1.0, "k2": 1.0, "h": 0.5, "steps": 200, "seed": 0, "sleep": 0.0, "cpu": 0.0}


def k2_upper_bound(k1: float, h: float = 0.5) -> float:
    """Largest stable k2 of the Euler-sampled PD loop (Jury: trace condition)."""
    return 2.0 / h + k1 * h / 2.0


def k2_lower_bound(k1: float, h: float = 0.5) -> float:
    """Smallest stable k2 of the Euler-sampled PD loop (Jury: determinant below 1)."""
    return k1 * h


def spectral_radius(k1: float, k2: float, h: float = 0.5) -> float:
    """Largest eigenvalue modulus of the loop's transition matrix A."""
    return float(np.max(np.abs(np.linalg.eigvals(np.array([[1.0, h], [-k1 * h, 1.0 - k2 * h]])))))


def _parse(overrides: list[str]) -> dict[str, float]:
    values = dict(DEFAULTS)
    for text in overrides:
        target, _, value = text.partition("=")
        component, _, name = target.partition(".")
        if component != "osc":
            raise ValueError(f"override {text!r}: expected component 'osc'")
        values[name] = float(value)
    return values


def oscillator(scenario_path: str, out_dir: str, overrides: list[str]) -> dict:
    """Simulate the loop and return its metrics (also written to out_dir/metrics.json).

    Metrics: ``rho`` (spectral radius, exact), ``decay`` (log growth per step measured from the
    simulated trajectory), ``diverged`` (1 if the state grew, else 0), ``rng_seed``, ``verdict``.
    """
    p = _parse(overrides)
    if "fail_k1" in p and p["k1"] == p["fail_k1"]:
        raise RuntimeError(f"chosen failure at k1 = {p['k1']:g}")
    if "report_k1" in p and p["k1"] == p["report_k1"]:
        return {"status": "failed", "error": f"chosen reported failure at k1 = {p['k1']:g}"}
    if "crash_k1" in p and p["k1"] == p["crash_k1"]:
        os.kill(os.getpid(), signal.SIGSEGV)
    if "hang_k1" in p and p["k1"] == p["hang_k1"]:
        while True:
            time.sleep(1.0)
    time.sleep(p["sleep"])
    end = time.process_time() + p["cpu"]
    while time.process_time() < end:
        sum(i * i for i in range(10_000))
    h, steps = p["h"], int(p["steps"])
    rng = np.random.default_rng(int(p["seed"]))
    a = np.array([[1.0, h], [-p["k1"] * h, 1.0 - p["k2"] * h]])
    z = np.array([1.0, 0.0]) + 0.01 * rng.standard_normal(2)
    start_norm = np.linalg.norm(z)
    for _ in range(steps):
        z = a @ z
    decay = float(np.log(np.linalg.norm(z) / start_norm) / steps)
    metrics = {
        "rho": spectral_radius(p["k1"], p["k2"], h),
        "decay": decay,
        "diverged": float(decay > 0.0),
        "rng_seed": int(p["seed"]),
        "verdict": "unstable" if decay > 0.0 else "stable",
    }
    if p.get("report_pid"):
        metrics["pid"] = os.getpid()
    Path(out_dir, "metrics.json").write_text(json.dumps(metrics))
    return metrics
