import math

import numpy as np
import pytest
from tests.conftest import turning_recording

from sideslip.observers import KinematicObserver, Monitored, kinematic_sideslip, stream
from sideslip.vehicle import get_vehicle


@pytest.mark.parametrize(
    "delta, lf, lr, expected",
    [
        (0.0, 1.134, 1.578, 0.0),
        # hand-computed: tan(0.1) = 0.100334672; ·1.578/2.712 = 0.0583806; atan -> 0.0583144
        (0.1, 1.134, 1.578, 0.0583144),
        (-0.1, 1.134, 1.578, -0.0583144),
        # lr = lf: atan(tan(δ)/2); δ = π/4 -> atan(0.5) = 0.4636476
        (math.pi / 4, 1.3, 1.3, 0.4636476),
    ],
)
def test_eq1_against_hand_computed_values(delta, lf, lr, expected):
    assert kinematic_sideslip(delta, lf, lr) == pytest.approx(expected, abs=2e-7)


def test_small_angle_limit_is_lr_over_l_times_delta():
    d = np.linspace(-1e-4, 1e-4, 11)
    np.testing.assert_allclose(kinematic_sideslip(d, 1.0, 1.5), 1.5 / 2.5 * d, rtol=1e-7)


def test_observer_streaming_equals_batch():
    obs = KinematicObserver(get_vehicle("stadtpilot-a6"))
    rec = turning_recording(n=500)
    for observer in (obs, Monitored(obs)):
        batch = observer.estimate(rec)
        streamed = stream(observer, rec)
        np.testing.assert_array_equal(batch.beta_rad, streamed.beta_rad)
        np.testing.assert_array_equal(batch.valid, streamed.valid)
