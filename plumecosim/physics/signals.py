"""Measures of a recorded signal shared by the runs' metrics (:mod:`plumecosim.mission.metrics`) and
verify's loops (:mod:`plumecosim.verify.robust_checks`)."""

from __future__ import annotations

import numpy as np


def yaw_rate_oscillation(t: np.ndarray, r: np.ndarray, after: np.ndarray, window: float = 5.0) -> float:
    """RMS (rad/s) of the yaw rate about its centred ``window``-second running mean, over the samples
    of ``after`` that have a whole window around them.

    The steady patrol turns slowly (its running mean); what is left is the heading's oscillation, the
    mode that grows when the sampled loop with the vessel's dynamics is unstable (``verify``, check 5).
    """
    step = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    half = max(0, min((r.size - 1) // 2, int(round(window / step / 2))))
    mean = np.convolve(r, np.ones(2 * half + 1) / (2 * half + 1), mode="valid")
    centred = slice(half, r.size - half)
    wobble = (r[centred] - mean)[after[centred]]
    return float(np.sqrt(np.mean(wobble**2))) if wobble.size else 0.0


#: Yaw-rate oscillation (rad/s, :func:`yaw_rate_oscillation`) above which a loop weaves rather than
#: patrols (issue 14's target for the runs). The one definition of a weave: verify's loops
#: (:mod:`plumecosim.verify.robust_checks`) and the runs' verdict (``tests/test_weave_agreement.py``)
#: both judge by :func:`weaves`.
WEAVE_TOL = 0.05


def weaves(oscillation) -> bool:
    """Whether a yaw-rate oscillation (rad/s; for several noise seeds of one setting, their mean)
    is beyond :data:`WEAVE_TOL`: the loop weaves."""
    return bool(float(np.mean(oscillation)) > WEAVE_TOL)
