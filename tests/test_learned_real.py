"""The learned observers on the real race-car log (../shared/data; skipped where absent):
quick trainings through the evaluation protocol must beat the kinematic model clearly."""

import numpy as np
import pytest
from tests.conftest import shared_path

from sideslip import make_observer, run_protocol
from sideslip.errors import ArtifactError

pytestmark = pytest.mark.shared_data


@pytest.fixture(scope="module")
def race():
    import sideslip.io as sio

    return sio.load(shared_path("stanford-250lm"))


@pytest.fixture(scope="module")
def kinematic_mae(race):
    return run_protocol(make_observer("kinematic", "revs-250lm"), race).scenarios["overall"].mae_mrad


@pytest.mark.parametrize("name", ["hybrid-mlp", "hybrid-gru"])
def test_quick_training_beats_kinematic_on_the_race_log(race, kinematic_mae, name):
    obs = make_observer(name, "revs-250lm", preset="quick", progress=False)
    res = run_protocol(obs, race)
    mae = res.scenarios["overall"].mae_mrad
    assert kinematic_mae > 30.0  # the kinematic model is far off at the limit
    assert mae < 0.5 * kinematic_mae
    # the race log has no wheel speeds: the model was built on speed_mps, and says so
    assert "speed_mps" in obs.input_channels()
    assert not any(c.startswith("wheel_speed") for c in obs.input_channels())
    # and it refuses a recording of another car
    with pytest.raises(ArtifactError):
        obs.estimate(race[0].with_meta(vehicle="me227-2021"))
    assert np.isfinite(obs.estimate(race[0]).beta_rad).all()
