import pickle

import numpy as np
import pytest

from sideslip.artifacts import load_artifact, save_artifact
from sideslip.errors import ArtifactError
from sideslip.observers import KinematicObserver, load_observer
from sideslip.vehicle import get_vehicle


def test_round_trip(tmp_path):
    p = save_artifact(tmp_path / "m.sideslip", observer="kinematic", config={"a": 1},
                      vehicle=get_vehicle("me227-2021").to_dict(), channels=["steer_angle_rad"],
                      arrays={"w": np.arange(6.0).reshape(2, 3)}, info={"x": 1.5})
    art = load_artifact(p)
    assert art.config == {"a": 1} and art.info == {"x": 1.5}
    np.testing.assert_array_equal(art.arrays["w"], np.arange(6.0).reshape(2, 3))


def test_observer_round_trip(tmp_path):
    obs = KinematicObserver(get_vehicle("revs-250lm"))
    p = obs.save(tmp_path / "k.sideslip")
    again = load_observer(p)
    assert isinstance(again, KinematicObserver) and again.vehicle == obs.vehicle


def test_tampered_truncated_and_foreign_files_are_refused(tmp_path):
    p = save_artifact(tmp_path / "m.sideslip", observer="kinematic", config={},
                      vehicle=get_vehicle("me227-2021").to_dict(), channels=[],
                      arrays={"w": np.ones(100)})
    raw = bytearray(p.read_bytes())
    raw[-8] ^= 0xFF  # flip bits inside the weights
    (tmp_path / "t.sideslip").write_bytes(bytes(raw))
    with pytest.raises(ArtifactError, match="checksum mismatch"):
        load_artifact(tmp_path / "t.sideslip")
    (tmp_path / "short.sideslip").write_bytes(bytes(raw[: len(raw) // 2]))
    with pytest.raises(ArtifactError, match="not a readable"):
        load_artifact(tmp_path / "short.sideslip")


def test_pickle_payload_is_never_executed(tmp_path):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    p = tmp_path / "evil.sideslip"
    p.write_bytes(pickle.dumps(Evil()))
    with pytest.raises(ArtifactError):
        load_observer(p)
    assert not marker.exists()
