"""Write the USV's reference result (FMI Cross-Check style CSVs) from the casadi expressions.

``python models/usv/make_reference.py`` writes ``reference/turn_in_current_in.csv`` (inputs held
over each 0.5 s step) and ``reference/turn_in_current_ref.csv`` (outputs at the communication
points), computed by :func:`plumecosim.physics.usv.simulate_reference` with the default
parameters, start values ``x0 = 1, y0 = -1, psi0 = 0.5, u0 = 0.5`` and ``max_substep = 0.01``.
"""

from pathlib import Path

import numpy as np

from plumecosim.physics import usv

REFERENCE_DIR = Path(__file__).resolve().parent / "reference"
STEP = 0.5
START = {"x0": 1.0, "y0": -1.0, "psi0": 0.5, "u0": 0.5}
OUTPUT_NAMES = [
    *usv.STATE_NAMES,
    *[f"sensor_x[{i}]" for i in range(1, 5)],
    *[f"sensor_y[{i}]" for i in range(1, 5)],
    "thrust_port",
    "thrust_stbd",
    "speed_over_ground",
]


def reference_inputs() -> np.ndarray:
    """60 s: straight at full thrust, a turn to port, a turn to starboard with reverse, all in a current."""
    n_max = usv.default_parameters()["n_max"]
    phases = [
        (40, [n_max, n_max]),
        (40, [0.3 * n_max, 0.9 * n_max]),
        (40, [0.8 * n_max, -0.5 * n_max]),
    ]
    rows = [[*command, 0.2, -0.15] for count, command in phases for _ in range(count)]
    return np.array(rows)


def reference_outputs(inputs: np.ndarray) -> np.ndarray:
    params = usv.default_parameters()
    initial = [START["x0"], START["y0"], START["psi0"], START["u0"], 0, 0, 0, 0]
    states = usv.simulate_reference(params, initial, inputs, STEP, 0.01)
    outputs = usv.usv_outputs().map(len(states))
    sensor_x, sensor_y, thrust, speed = (
        np.asarray(out).T
        for out in outputs(
            states.T,
            usv.parameter_vector(params),
            usv.DEFAULT_SENSOR_OFFSET_X,
            usv.DEFAULT_SENSOR_OFFSET_Y,
        )
    )
    return np.column_stack([states, sensor_x, sensor_y, thrust, speed])


def write_csv(path: Path, names: list[str], time: np.ndarray, values: np.ndarray) -> None:
    lines = [",".join(f'"{name}"' for name in ["time", *names])]
    lines += [",".join(repr(float(x)) for x in (t, *row)) for t, row in zip(time, values, strict=True)]
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    REFERENCE_DIR.mkdir(exist_ok=True)
    inputs = reference_inputs()
    time = STEP * np.arange(len(inputs) + 1)
    # The last input row repeats the one before so that every communication point has an input.
    write_csv(
        REFERENCE_DIR / "turn_in_current_in.csv",
        list(usv.INPUT_NAMES),
        time,
        np.vstack([inputs, inputs[-1]]),
    )
    write_csv(REFERENCE_DIR / "turn_in_current_ref.csv", OUTPUT_NAMES, time, reference_outputs(inputs))


if __name__ == "__main__":
    main()
