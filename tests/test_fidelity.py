"""The physical-fidelity floors of the model, measured on flat ground with the 2-D law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from zoe_env.fidelity import drive_flat


@pytest.mark.parametrize("radius", [3.0, -3.0, 5.0, -5.0, 10.0, -10.0])
def test_arc_radius_within_2_percent_and_low_slip(radius):
    result = drive_flat(radius)
    assert abs(result.radius_error_pct) < 2.0
    # eq. (12) with the centre speed in the wheel's plane; medians over the steady phase,
    # since slip near instantaneous transients is noisy (docs/prototype-findings.md)
    assert np.all(np.abs(result.slip_median_pct) < 3.0)
    assert result.slip_p95_pct < 5.0


def test_straight_run_drifts_less_than_0_2_degrees():
    result = drive_flat(math.inf)
    assert result.distance >= 20.0
    assert abs(result.drift_deg) < 0.2
    assert np.all(np.abs(result.slip_median_pct) < 3.0)
