"""What verify checks: :class:`VerifyConfig`, read from a scenario through the same System loading
and ``--set`` rules as ``plumecosim run``."""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from plumecosim.errors import PlumecosimError
from plumecosim.physics import controller as law
from plumecosim.physics import usv
from plumecosim.physics.plume_exact import plume_from_dict
from plumecosim.runtime.system import System, apply_overrides, load_system
from plumecosim.schema import ConfigError, Field, Override, as_overrides, check_table, did_you_mean
from plumecosim.toolchain.limits import parse_limit

VARIANT_NAMES = {0: "derived", 1: "printed", 2: "robust", 3: "integrity"}
#: The vessel-aware variants: each has its own loops (:mod:`plumecosim.verify.robust_checks`).
VESSEL_VARIANTS = (2, 3)


#: Gauss-Legendre nodes of a scenario's continuous source (relative error against 400 nodes within
#: 2 m of Case 1's curve at mid-run: c 5e-14, its gradient 6e-13, its Hessian 1.3e-10)
FIELD_NODES = 96
CHECKS = ("level_set", "closed_loop", "sampled_loop", "observability", "vessel_loop")
#: The vessel-aware variants' two more checks (only when one is analysed).
ROBUST_CHECKS = ("convergence", "region_of_attraction")
#: The integrity variant's one more check (:mod:`plumecosim.verify.integrity_check`).
INTEGRITY_CHECKS = ("integrity",)


def _four(values: list) -> bool:
    return len(values) == 4


#: A verify config's keys (a ``[verify]`` table, or a plain file's top level): what
#: :meth:`VerifyConfig.from_dict` checks before the controller's, the vessel's and the plume's own
#: checks (their parameters' names and limits)
VERIFY_SCHEMA = {
    "controller": Field(dict, "controller parameters by name", default=None),
    "sensor_offset_x": Field(
        list,
        "the sensors' body-frame x offsets",
        default=None,
        items=float,
        check=(_four, "4 values"),
        unit="m",
    ),
    "sensor_offset_y": Field(
        list,
        "the sensors' body-frame y offsets",
        default=None,
        items=float,
        check=(_four, "4 values"),
        unit="m",
    ),
    "plume": Field(dict, "the exact plume (plumecosim.physics.plume_exact.plume_from_dict)", default=None),
    "n_points": Field(int, "points sampled on the curve", default=None, low=3),
    "time": Field(float, "when a time-varying plume is analysed", default=None, unit="s"),
    "noise_std": Field(float, "per-sensor noise", default=None, low=0, unit="ppb"),
    "variants": Field(
        list, "the law variants reported", default=None, items=int, choices=tuple(VARIANT_NAMES)
    ),
    "vessel": Field(dict, "USV parameters by name", default=None),
    "sensor_response_time": Field(float, "the fluorometers' first-order lag", default=None, low=0, unit="s"),
    "run": Field(dict, "how the scenario runs the loop", default=None),
    "features": Field(dict, "what the real system has", default=None),
}


@dataclass
class VerifyConfig:
    """What to verify: controller parameters, sensor layout, exact plume, sampling of the curve.

    ``controller`` holds controller parameters by name (:data:`plumecosim.physics.controller.PARAMETERS`;
    the missing ones take their defaults); ``sensor_offset_x``/``_y`` are body-frame offsets (m,
    x forward, y to port) from the vessel origin; ``time`` (s) is when a time-varying plume is
    analysed; ``noise_std`` (ppb) the per-sensor noise for the noise gains; ``variants`` the law
    variants to report (0 derived, 1 printed); each check's ``passed`` is that of the configured
    ``controller["law_variant"]`` (:attr:`judged_variant`); ``vessel`` holds USV parameters by name
    (:data:`plumecosim.physics.usv.PARAMETER_NAMES`; the missing ones take their defaults) and
    ``sensor_response_time`` (s) the fluorometers' first-order lag, for check 5. ``run`` holds how
    the scenario runs the loop (:class:`plumecosim.verify.scenario_loop.RunConditions`: macro step,
    scheme, start pose, noise and its seed, calibration errors, stirring, grid...) and ``features``
    what the real system has (:func:`plumecosim.verify.coverage.scenario_features`); both empty for a
    plain config, which describes only verify's own models.
    """

    controller: dict[str, float] = field(default_factory=dict)
    sensor_offset_x: tuple[float, ...] = usv.DEFAULT_SENSOR_OFFSET_X
    sensor_offset_y: tuple[float, ...] = usv.DEFAULT_SENSOR_OFFSET_Y
    plume: dict[str, Any] = field(
        default_factory=lambda: {"type": "steady_source", "q": 500.0, "k": 1.2, "current": (0.1, 0.05)}
    )
    n_points: int = 24
    time: float = 0.0
    noise_std: float = 0.1
    variants: tuple[int, ...] = (0, 1)
    vessel: dict[str, float] = field(default_factory=dict)
    sensor_response_time: float = 0.1  # s, the Sensor FMU's default (tests check they agree)
    run: dict[str, Any] = field(default_factory=dict)
    features: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(
        cls,
        data: dict[str, Any],
        path: str | Path = "verify config",
        text: str | None = None,
        section: str = "verify",
    ) -> VerifyConfig:
        """Build and check a config from a plain mapping (e.g. a scenario file's ``[verify]`` table)
        against :data:`VERIFY_SCHEMA`; ``path`` and ``text`` (the file's) let an error name the file
        and the key's line, ``section`` the table (``""``: the file's top level).

        Raises
        ------
        ValueError
            On an unknown key or a bad value, naming the key and what was expected.
        """
        try:
            checked = check_table(path, section, data, VERIFY_SCHEMA, text)
        except ConfigError as error:
            raise ValueError(str(error)) from None
        config = cls(**{k: v for k, v in checked.items() if k in data})
        config.sensor_offset_x = tuple(float(v) for v in config.sensor_offset_x)
        config.sensor_offset_y = tuple(float(v) for v in config.sensor_offset_y)
        config.variants = tuple(int(v) for v in config.variants)
        law.parameter_vector(config.controller)  # raises on an unknown controller parameter
        _check_limits("controller", config.controller, law.PARAMETER_LIMITS)
        unknown_vessel = sorted(set(config.vessel) - set(usv.PARAMETER_NAMES))
        if unknown_vessel:
            raise ValueError(
                f"verify.vessel: unknown USV parameter(s) {unknown_vessel}; "
                f"{did_you_mean(unknown_vessel[0], usv.PARAMETER_NAMES)}known: {list(usv.PARAMETER_NAMES)}"
            )
        _check_limits("vessel", config.vessel, usv.PARAMETER_LIMITS)
        if all(v in config.variants for v in VESSEL_VARIANTS):
            raise ValueError(
                f"verify.variants = {list(config.variants)}: expected at most one of 2 (robust) and 3 "
                "(integrity): their loops are verify's checks 5-8, run for one of them"
            )
        if config.judged_variant in VESSEL_VARIANTS:
            config.variants = tuple(v for v in config.variants if v not in VESSEL_VARIANTS)
        if config.judged_variant not in config.variants:
            config.variants = (*config.variants, config.judged_variant)
        plume_from_dict(config.plume)
        from plumecosim.verify.scenario_loop import RunConditions

        RunConditions.from_dict(config.run)  # raises on an unknown key
        return config

    @property
    def law_variants(self) -> tuple[int, ...]:
        """The variants of the paper's law among :attr:`variants` (0 derived, 1 printed): the checks of
        :mod:`plumecosim.verify` build their loops from ``control_tick``; the robust variant (2) has its
        own (:mod:`plumecosim.verify.robust_checks`)."""
        return tuple(v for v in self.variants if v in (0, 1))

    @property
    def vessel_variant(self) -> int | None:
        """The vessel-aware variant among :attr:`variants` (2 robust or 3 integrity; at most one: the
        judged one when it is vessel-aware), whose own loops verify runs; None when there is none."""
        return next((v for v in (3, 2) if v in self.variants), None)

    @property
    def judged_variant(self) -> int:
        """The variant the configured controller runs (``controller["law_variant"]``, default 0): the
        verdicts are its; the other variant is reported for comparison."""
        return int(self.controller.get("law_variant", 0))

    def parameters(self, variant: int) -> np.ndarray:
        """Controller parameter vector with ``law_variant`` set to ``variant``, without the integrity
        tick's calibration turn (``calibration_turn`` 0: a one-time manoeuvre, not the patrol verify's
        loops judge; a scenario whose mission outlasts its delay has the coverage feature
        ``calibration_turn``, which no check's model includes)."""
        return np.array(
            law.parameter_vector({**self.controller, "law_variant": variant, "calibration_turn": 0.0})
        )


def _check_limits(component: str, values: dict[str, float], limits: dict) -> None:
    """The limits the component's FMU applies (its table: ``PARAMETER_LIMITS`` of
    :mod:`plumecosim.physics.controller` or :mod:`plumecosim.physics.usv`), read by
    :mod:`plumecosim.toolchain.limits` as the FMU's build reads them."""
    for name, value in values.items():
        if name in limits:
            limit = parse_limit(limits[name], f"{component}.{name}")
            if isinstance(value, bool) or not isinstance(value, int | float) or not limit.allows(value):
                raise ValueError(f"{component}.{name} = {value!r}: expected {limit.expected}")


def parameter(p: np.ndarray, name: str) -> float:
    """The value of controller parameter ``name`` in the parameter vector ``p``."""
    return float(p[law.PARAMETER_NAMES.index(name)])


class VerifyConfigError(PlumecosimError, ValueError):
    """A verify config (or override) that cannot be used, naming the file and key."""


def _plain_overrides(data: dict[str, Any], overrides: list[Override | str] | tuple) -> dict[str, Any]:
    """A plain verify config (no components) with ``controller.<param>=v`` / ``usv.<param>=v``
    applied: these are the only components a plain config has."""
    data = dict(data)
    for table in ("controller", "vessel"):  # copied; one that is no table is refused by the schema
        data[table] = dict(data.get(table, {})) if isinstance(data.get(table, {}), dict) else data[table]
    known = {"controller": law.PARAMETER_NAMES, "usv": usv.PARAMETER_NAMES}
    malformed = [o for o in overrides if isinstance(o, str) and "=" not in o]
    if malformed:
        raise VerifyConfigError(f"--set {malformed[0]}: expected comp.param=value")
    for item in as_overrides(overrides):
        component, dot, name = item.key.partition(".")
        if not (dot and name):
            raise VerifyConfigError(f"{item.where}: expected comp.param=value")
        if component not in known:
            raise VerifyConfigError(
                f"{item.where}: a verify config has no component {component!r}; "
                f"{did_you_mean(component, known)}expected controller or usv"
            )
        if name not in known[component]:
            raise VerifyConfigError(
                f"{item.where}: unknown {component} parameter {name!r}; "
                f"{did_you_mean(name, known[component])}known: {list(known[component])}"
            )
        value = item.value
        if isinstance(value, bool) or not isinstance(value, int | float):
            shown = item.text.partition("=")[2].strip()
            raise VerifyConfigError(f"{item.where}: expected a number, got {shown!r}")
        table = data["controller" if component == "controller" else "vessel"]
        if isinstance(table, dict):
            table[name] = float(value)
    return data


def load_config(path: Path, overrides: list[str] | tuple[str, ...] = ()) -> VerifyConfig:
    """Read a verify config from a scenario or system file (:func:`config_from_system`, loaded and
    overridden as ``plumecosim run`` does), or from a plain TOML/JSON config (its ``verify`` table, else
    the whole file) with ``controller.*``/``usv.*`` overrides.

    Raises
    ------
    PlumecosimError
        On a file, key or override that cannot be used, naming it.
    """
    path = Path(path)
    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (OSError, ValueError) as error:
        raise VerifyConfigError(f"{path}: cannot read verify config: {error}") from None
    if "verify" not in data and ("components" in data or "base" in data):  # a system file, or one on a base
        system = load_system(path)
        if "controller" not in system.components:
            raise VerifyConfigError(
                f"{path}: components: no component 'controller'; expected a scenario with a controller "
                "(verify checks the controller's parameters)"
            )
        data = config_from_system(apply_overrides(system, list(overrides)) if overrides else system)
        where, section, lines = f"{path} (the verify config made of it)", "verify", None
    else:
        where, section, lines = path, ("verify" if "verify" in data else ""), text
        data = _plain_overrides(data.get("verify", data), overrides)
    try:
        return VerifyConfig.from_dict(data, where, lines, section)
    except (ValueError, KeyError, TypeError) as error:
        message = str(error)
        raise VerifyConfigError(message if message.startswith(str(path)) else f"{path}: {message}") from None


def config_from_system(system: System) -> dict[str, Any]:
    """A verify config from a scenario: the controller's gains, the vessel's sensor layout, the exact
    plume of the scenario's source (the continuous source with its release rate, diffusivity, current
    and position, switched on ``spinup_time`` before the run, as the Plume FMU spins up; taken at the
    middle of the run), the USV parameters the scenario sets, the fluorometers' response time and noise
    (each as the run uses it, :meth:`~plumecosim.runtime.system.System.parameter`), how the scenario
    runs the loop (``run``) and the real system's features (``features``,
    :mod:`plumecosim.verify.coverage`). A scenario whose controller runs the robust variant is verified
    for that variant alone (``variants``)."""

    def values(component: str, names: tuple[str, ...]) -> dict[str, float] | None:
        variables = system.variables.get(component, {})
        if not all(n in variables for n in names):
            return None
        return {n: float(system.parameter(component, n)) for n in names}

    def given(component: str, known: tuple[str, ...]) -> dict[str, Any]:
        spec = system.components.get(component)
        return {k: v for k, v in (spec.parameters if spec else {}).items() if k in known}

    vessel = {k: float(v) for k, v in given("usv", usv.PARAMETER_NAMES).items()}
    config: dict[str, Any] = {"controller": given("controller", law.PARAMETER_NAMES), "vessel": vessel}
    response = values("sensor", ("response_time",))
    if response:
        config["sensor_response_time"] = response["response_time"]
    offsets = values("usv", tuple(f"sensor_offset_{a}[{i}]" for a in "xy" for i in range(1, 5)))
    if offsets:
        config["sensor_offset_x"] = [offsets[f"sensor_offset_x[{i}]"] for i in range(1, 5)]
        config["sensor_offset_y"] = [offsets[f"sensor_offset_y[{i}]"] for i in range(1, 5)]
    plume = values(
        "plume", ("release_rate", "k", "current_u0", "current_v0", "source_x", "source_y", "spinup_time")
    )
    if plume:
        config["plume"] = {
            "type": "continuous_source",
            "q": plume["release_rate"],
            "k": plume["k"],
            "current": (plume["current_u0"], plume["current_v0"]),
            "x_s": plume["source_x"],
            "y_s": plume["source_y"],
            "t_on": system.start - plume["spinup_time"],
            "nodes": FIELD_NODES,
        }
        turn = values("plume", ("current_turn_rate",))
        if turn and turn["current_turn_rate"] != 0:
            config["plume"] |= {"turn_rate": turn["current_turn_rate"], "t_turn": system.start}
        config["time"] = 0.5 * (system.start + system.stop)
    from plumecosim.verify.coverage import run_conditions, scenario_features

    if "noise_std" in system.variables.get("sensor", {}):
        config["noise_std"] = float(system.parameter("sensor", "noise_std"))
    if int(config["controller"].get("law_variant", 0)) in VESSEL_VARIANTS:
        # a vessel-aware variant's own checks; the paper's law: its scenario
        config["variants"] = (int(config["controller"]["law_variant"]),)
    config["run"] = run_conditions(system)
    config["features"] = scenario_features(system)
    return config
