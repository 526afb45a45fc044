"""What each check of verify covers: the features of the real system a scenario runs, against the
features each check's model includes.

:func:`scenario_features` reads them from a scenario (a :class:`~plumecosim.runtime.system.System`,
its overrides applied): sensor noise (with its level and the level the robust filter is told),
calibration errors, drift, the ADC, sample-and-hold, the current meter's noise and bias, the vessel's
stirring, a turning current, the growing plume, a moving or switched source, a puff, the grid and its
transport period, the master's scheme, order and macro step (its coupling delay), a sensor in the
loop, fluorometer faults (``[[events]]`` on ``sensor.c_meas``) and other ``[[events]]`` when the
system has them. :data:`MODELS` is what each check's model
includes; :func:`coverage` is what a check misses: a check whose model omits a feature the scenario
has reports NOT COVERED rather than PASS (``plumecosim verify --strict`` makes that fail). A plain
verify config (no scenario) has no features: it describes verify's own models only.
"""

from __future__ import annotations

import math
from typing import Any

from plumecosim.runtime.events import array_elements

#: Every feature :func:`scenario_features` detects, with what it is, for the report.
FEATURES: dict[str, str] = {
    "sensor_noise": "white noise on the fluorometers' readings",
    "calibration_errors": "per-unit calibration scale and offset errors",
    "sensor_drift": "slow drift of the fluorometers (Ornstein-Uhlenbeck)",
    "adc": "analog output, 0-5 V clipping, ADC quantisation and the detection limit",
    "sample_and_hold": "fluorometer samples at their own instants, held between them",
    "current_meter_noise": "noise and bias of the measured current",
    "vessel_stirring": "the vessel's prop-wash mixing the plume (plume.vessel_mixing)",
    "turning_current": "a current whose direction turns (plume.current_turn_rate)",
    "current_file": "a current varying in space and time from a file (scenario.currents, plume.current_file)",
    "land_mask": "a shoreline: land closing the plume, grounding the vessel (scenario.land, plume.land_file)",
    "turbulence": "turbulent patchiness: the plume stirred by seeded random eddies (plume.turbulence)",
    "propeller_jets": "the propellers' jets mixing clean water into the dye layer (plume.wash)",
    "growing_plume": "the plume growing during the run (continuous source switched on before it)",
    "moving_source": "a drifting or switched source (source_drift_*, source_on/off_time)",
    "puff": "an initial puff (plume.puff_mass)",
    "grid_and_transport": "the plume on cells, its transport in periods (dx, transport_period)",
    "coupling_delay": "the master's macro step, scheme and order (the exchange delay)",
    "sensor_in_the_loop": "a sensor that is not the Sensor FMU (hardware in the loop)",
    "sensor_faults": "fluorometer faults: [[events]] on sensor.c_meas (dead, stuck, drifting, intermittent)",
    "events": "time-triggered overrides of other variables ([[events]])",
    "calibration_turn": "the integrity controller's calibration turn on the spot, once the mission "
    "outlasts controller.calibration_delay (verify's loops run the patrol without it)",
}

#: The master arrangements the scenario loop reproduces (:mod:`plumecosim.verify.scenario_loop`).
SUPPORTED_ORDERS = (("usv", "plume", "sensor", "controller"),)

_SCENARIO_LOOP = frozenset(
    {
        "sensor_noise",
        "calibration_errors",
        "adc",
        "sample_and_hold",
        "current_meter_noise",
        "vessel_stirring",
        "turning_current",
        "growing_plume",
        "grid_and_transport",
        "coupling_delay",
        "sensor_faults",
    }
)

#: The features each check's model includes, by ``(check, variant)``; variant "law" (the paper's law
#: variants), "robust" or "integrity" (the vessel-aware variants: the same guidance; the integrity
#: variant's loops run its own tick, with the bank of filters, isolation and honest modes).
MODELS: dict[tuple[str, str], frozenset[str]] = {
    ("level_set", "law"): frozenset(),
    ("closed_loop", "law"): frozenset(),
    ("sampled_loop", "law"): frozenset(),
    ("observability", "law"): frozenset({"sensor_noise"}),
    ("vessel_loop", "law"): frozenset(),
    **{
        (check, variant): features
        for variant in ("robust", "integrity")
        for check, features in {
            "level_set": frozenset({"growing_plume"}),
            "closed_loop": frozenset(),
            "sampled_loop": frozenset(),
            "observability": frozenset({"sensor_noise"}),
            "vessel_loop": _SCENARIO_LOOP,
            "convergence": frozenset(),
            "region_of_attraction": _SCENARIO_LOOP,
        }.items()
    },
    ("integrity", "integrity"): _SCENARIO_LOOP,
}


def _nonzero(values) -> bool:
    return any(abs(float(v)) > 0 for v in values)


def scenario_features(system) -> dict[str, Any]:
    """The features of the real system a scenario runs, each with the values that describe it."""
    features: dict[str, Any] = {}

    def par(component: str, name: str, default=None):
        if component not in system.components or name not in system.variables.get(component, {}):
            return default
        value = system.parameter(component, name)
        return default if value is None else value

    components = system.components
    sensor_spec = components.get("sensor")
    is_sensor_fmu = sensor_spec is not None and "Sensor" in str(getattr(sensor_spec, "fmu", "") or "")
    if sensor_spec is not None and not is_sensor_fmu:
        features["sensor_in_the_loop"] = {"component": str(getattr(sensor_spec, "python", "") or "")}
    if "sensor" in system.variables:
        noise = float(par("sensor", "noise_std", 0.0))
        if noise > 0:
            told = None
            if "controller" in components:
                told = par("controller", "kf_noise")
            features["sensor_noise"] = {"std_ppb": noise, "filter_told_ppb": told}
        scale = [par("sensor", f"cal_scale_error[{i}]", 0.0) for i in range(1, 5)]
        offset = [par("sensor", f"cal_offset_error[{i}]", 0.0) for i in range(1, 5)]
        if _nonzero(scale) or _nonzero(offset):
            features["calibration_errors"] = {"scale": scale, "offset_ppb": offset}
        if float(par("sensor", "drift_std", 0.0)) > 0:
            features["sensor_drift"] = {"std_ppb": float(par("sensor", "drift_std"))}
        features["adc"] = {"bits": par("sensor", "adc_bits"), "range_v": par("sensor", "adc_range")}
        features["sample_and_hold"] = {"sample_period_s": par("sensor", "sample_period")}
        bias = [par("sensor", "current_bias_u", 0.0), par("sensor", "current_bias_v", 0.0)]
        current_noise = float(par("sensor", "current_noise_std", 0.0))
        if current_noise > 0 or _nonzero(bias):
            features["current_meter_noise"] = {"std_m_s": current_noise, "bias_m_s": bias}
    if "plume" in system.variables:
        if bool(par("plume", "vessel_mixing", False)):
            features["vessel_stirring"] = {
                n: par("plume", f"vessel_mixing_{n}") for n in ("k", "thrust", "radius")
            }
        if float(par("plume", "current_turn_rate", 0.0)) != 0:
            features["turning_current"] = {"rate_rad_s": par("plume", "current_turn_rate")}
        named = (getattr(system, "scenario", None) or {}).get("currents")
        if par("plume", "current_file", "") or named:
            features["current_file"] = {"file": named or par("plume", "current_file")}
        land = (getattr(system, "scenario", None) or {}).get("land")
        if par("plume", "land_file", "") or land is not None:
            features["land_mask"] = {"file": par("plume", "land_file", "") or str(land)}
        if bool(par("plume", "turbulence", False)):
            features["turbulence"] = {
                n: par("plume", f"turbulence_{n}") for n in ("rms", "outer_scale", "inner_scale", "seed")
            }
        if bool(par("plume", "wash", False)):
            features["propeller_jets"] = {
                n: par("plume", f"wash_{n}") for n in ("propeller_diameter", "layer_depth", "clean_share")
            }
        if float(par("plume", "release_rate", 0.0)) > 0:
            features["growing_plume"] = {"spinup_time_s": par("plume", "spinup_time")}
        on, off = (
            float(par("plume", "source_on_time", -math.inf)),
            float(par("plume", "source_off_time", math.inf)),
        )
        drift = [par("plume", "source_drift_u", 0.0), par("plume", "source_drift_v", 0.0)]
        if _nonzero(drift) or system.start < on < system.stop or system.start < off < system.stop:
            features["moving_source"] = {"drift_m_s": drift, "on_s": on, "off_s": off}
        if float(par("plume", "puff_mass", 0.0)) > 0:
            features["puff"] = {"mass": par("plume", "puff_mass")}
        features["grid_and_transport"] = {
            "dx_m": par("plume", "dx"),
            "transport_period_s": par("plume", "transport_period"),
            "scheme": par("plume", "scheme"),
        }
    order = tuple(system.order) if system.order else None
    features["coupling_delay"] = {"step_s": system.step, "scheme": system.scheme, "order": order}
    faults, others = split_events(system)
    if faults:
        features["sensor_faults"] = {"count": len(faults), "targets": sorted({f["target"] for f in faults})}
    if others:
        features["events"] = {"count": len(others)}
    if "controller" in system.variables and int(par("controller", "law_variant", 0)) == 3:
        turn, delay = (
            float(par("controller", "calibration_turn", 0.0)),
            par("controller", "calibration_delay"),
        )
        if turn > 0 and delay is not None and system.stop - system.start > float(delay):
            features["calibration_turn"] = {"turn_rad": turn, "after_s": float(delay)}
    return features


def split_events(system) -> tuple[list[dict[str, Any]], list[Any]]:
    """The scenario's ``[[events]]``: those on the fluorometers' outputs (``sensor.c_meas``, one table
    per element, as :class:`plumecosim.verify.scenario_loop.RunConditions` takes them), and the others."""
    faults, others = [], []
    variables = system.variables.get("sensor", {})
    for event in getattr(system, "events", ()) or ():
        component, _, name = event.target.partition(".")
        if component == "sensor" and name.partition("[")[0] == "c_meas":
            faults += [{**event.as_dict(), "target": f"sensor.{n}"} for n in array_elements(variables, name)]
        else:
            others.append(event)
    return faults, others


def run_conditions(system) -> dict[str, Any]:
    """The scenario's conditions as :class:`plumecosim.verify.scenario_loop.RunConditions` takes them."""

    def par(component: str, name: str, default=None):
        if component not in system.components or name not in system.variables.get(component, {}):
            return default
        value = system.parameter(component, name)
        return default if value is None else value

    run: dict[str, Any] = {
        "start": system.start,
        "stop": system.stop,
        "transient": float(system.scenario.get("transient", 20.0)),
        "step": system.step,
        "scheme": system.scheme,
        "order": list(system.order) if system.order else [],
    }
    if "usv" in system.variables:
        run["pose"] = [float(par("usv", n, 0.0)) for n in ("x0", "y0", "psi0", "u0")]
        run["max_substep"] = float(par("usv", "max_substep", 0.01))
    if "sensor" in system.variables:
        run |= {
            "noise_std": float(par("sensor", "noise_std", 0.0)),
            "seed": int(par("sensor", "seed", 1)),
            "sample_period": float(par("sensor", "sample_period", 0.1)),
            "response_time": float(par("sensor", "response_time", 0.1)),
            "gain": [int(par("sensor", f"gain[{i}]", 10)) for i in range(1, 5)],
            "blank_voltage": [float(par("sensor", f"blank_voltage[{i}]", 0.0)) for i in range(1, 5)],
            "cal_scale_error": [float(par("sensor", f"cal_scale_error[{i}]", 0.0)) for i in range(1, 5)],
            "cal_offset_error": [float(par("sensor", f"cal_offset_error[{i}]", 0.0)) for i in range(1, 5)],
            "adc_bits": int(par("sensor", "adc_bits", 16)),
            "adc_range": float(par("sensor", "adc_range", 6.144)),
            "detection_limit": float(par("sensor", "detection_limit", 0.01)),
            "current_noise_std": float(par("sensor", "current_noise_std", 0.0)),
            "current_bias": [
                float(par("sensor", "current_bias_u", 0.0)),
                float(par("sensor", "current_bias_v", 0.0)),
            ],
        }
    if "plume" in system.variables:
        run |= {
            "vessel_mixing": bool(par("plume", "vessel_mixing", False)),
            "vessel_mixing_k": float(par("plume", "vessel_mixing_k", 2.0)),
            "vessel_mixing_thrust": float(par("plume", "vessel_mixing_thrust", 50.0)),
            "vessel_mixing_radius": float(par("plume", "vessel_mixing_radius", 1.0)),
            "dx": float(par("plume", "dx", 0.25)),
            "grid_origin": [float(par("plume", "x_min", -40.0)), float(par("plume", "y_min", -40.0))],
            "transport_period": float(par("plume", "transport_period", 0.0)),
        }
    faults, _ = split_events(system)
    if faults:
        run["faults"] = faults
    return run


def coverage(check: str, variant: str, features: dict[str, Any]) -> dict[str, Any]:
    """What check ``check``'s model (of ``variant``: "robust", "integrity" or a paper law variant)
    includes of the scenario's ``features`` and what it misses; ``covered`` when it misses nothing."""
    kind = variant if variant in ("robust", "integrity") else "law"
    includes = MODELS.get((check, kind), frozenset())
    missing = [f for f in features if f not in includes]
    if "coupling_delay" in features and "coupling_delay" in includes:
        master = features["coupling_delay"]
        order = tuple(master.get("order") or ())
        supported = master.get("scheme") == "jacobi" or order in SUPPORTED_ORDERS
        if not supported:
            missing.append("coupling_delay")
    return {
        "includes": sorted(f for f in includes if f in features and f not in missing),
        "missing": missing,
        "covered": not missing,
    }


def verdict(passed: bool | None, cover: dict[str, Any]) -> str:
    """``FAIL`` when the check fails, else ``NOT COVERED`` when its model misses a feature, else ``PASS``."""
    if passed is False:
        return "FAIL"
    return "PASS" if cover["covered"] else "NOT COVERED"


def _variant(config) -> str:
    """The judged variant as :func:`coverage` takes it: "robust" (law_variant 2), "integrity" (3) or
    the paper's law."""
    return {2: "robust", 3: "integrity"}.get(config.judged_variant, "law")


def judge(results: dict[str, Any], config) -> None:
    """Add to each check of ``results`` its ``coverage`` (:func:`coverage` for the judged variant) and
    its ``verdict`` (:func:`verdict`); to ``results`` the scenario's ``features``, the ``failed`` checks,
    the ``not_covered`` ones with what each misses, and the overall ``verdict`` (FAIL if a check fails,
    else NOT COVERED if a check misses a feature, else PASS)."""
    variant = _variant(config)
    features = dict(config.features)
    for name in results["checks"]:
        entry = results[name]
        cover = coverage(name, variant, features)
        entry["coverage"] = cover
        entry["verdict"] = verdict(entry.get("passed"), cover)
    results["features"] = features
    results["failed"] = [n for n in results["checks"] if results[n]["verdict"] == "FAIL"]
    results["not_covered"] = {
        n: results[n]["coverage"]["missing"]
        for n in results["checks"]
        if results[n]["verdict"] == "NOT COVERED"
    }
    results["verdict"] = (
        "FAIL" if results["failed"] else ("NOT COVERED" if results["not_covered"] else "PASS")
    )


def verdict_line(name: str, entry: dict[str, Any]) -> str:
    """``name: VERDICT`` and, when its model misses features, which (the console's and the report's)."""
    missing = entry["coverage"]["missing"]
    return f"{name}: {entry['verdict']}" + (f" (model omits: {', '.join(missing)})" if missing else "")


def markdown_lines(results: dict[str, Any]) -> list[str]:
    """The report's verdicts, one line per check with its coverage: what of the scenario's features its
    model includes and what it omits."""
    lines = []
    for name in results["checks"]:
        entry = results[name]
        cover = entry["coverage"]
        includes = ", ".join(cover["includes"]) or "none of them"
        omits = ", ".join(cover["missing"]) or "nothing"
        lines.append(f"- {name}: **{entry['verdict']}**; coverage: includes {includes}; omits {omits}")
    features = ", ".join(results.get("features", {})) or "none (a plain config: verify's own models)"
    return [*lines, "", f"The scenario's features: {features}.", "", f"Overall: **{results['verdict']}**"]


def summary(results: dict[str, Any]) -> str:
    """The console's last line: the overall verdict, the failed and the not-covered checks named."""
    parts = [results["verdict"]]
    if results["failed"]:
        parts.append("failed: " + ", ".join(results["failed"]))
    if results["not_covered"]:
        parts.append(
            "not covered: "
            + "; ".join(f"{n} (omits {', '.join(m)})" for n, m in results["not_covered"].items())
        )
    return "; ".join(parts)


def judged(name: str, entry: dict[str, Any], config) -> dict[str, Any]:
    """``entry`` of check ``name`` with its coverage and verdict for the judged variant (the console's
    line as soon as the check is done)."""
    cover = coverage(name, _variant(config), dict(config.features))
    return {**entry, "coverage": cover, "verdict": verdict(entry.get("passed"), cover)}
