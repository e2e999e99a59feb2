"""``sideslip estimate --out beta.mcap``: β̂, σ and validity as a ROS 2 topic on the drive's own
time stamps, read back with the mcap reader to the bit (against the Parquet file the same
command writes) and on the input bag's header stamps."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from tests.bus_logs import ROS_MAPPING, write_mcap

from sideslip.cli import main
from sideslip.io.estimates import ESTIMATE_TOPIC, ESTIMATE_TYPE

pytest.importorskip("mcap_ros2")


def _decoded(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(schema.name, channel.topic, msg.log_time, m)
                for schema, channel, msg, m in reader.iter_decoded_messages()]


@pytest.mark.parametrize("observer", ["kinematic", "ekf-dbm"])
def test_estimates_in_mcap_are_the_parquet_ones_to_the_bit_on_the_drive_stamps(tmp_path,
                                                                               observer):
    bag = write_mcap(tmp_path / "drive.mcap")
    (tmp_path / "robot.toml").write_text(ROS_MAPPING)
    outs = {}
    for suffix in (".mcap", ".parquet"):
        out = CliRunner().invoke(main, ["estimate", "--observer", observer, str(bag),
                                        "--mapping", str(tmp_path / "robot.toml"),
                                        "--out", str(tmp_path / f"beta{suffix}")])
        assert out.exit_code == 0, out.output
        outs[suffix] = tmp_path / f"beta{suffix}"
    ref = pd.read_parquet(outs[".parquet"])
    got = _decoded(outs[".mcap"])
    assert len(got) == len(ref)
    assert {(s, t) for s, t, _, _ in got} == {(ESTIMATE_TYPE, ESTIMATE_TOPIC)}
    beta = np.array([m.beta_rad for *_, m in got])
    sigma = np.array([m.sigma_rad for *_, m in got])
    valid = np.array([m.valid for *_, m in got])
    assert beta.tobytes() == ref["beta_hat_rad"].to_numpy().tobytes()
    assert sigma.tobytes() == ref["sigma_rad"].to_numpy().tobytes()
    assert np.array_equal(valid, ref["valid"].to_numpy())
    assert {m.recording for *_, m in got} == set(ref["recording"])
    # the stamps are the input bag's IMU header stamps, and the log times equal them
    imu = [m.header.stamp for s, topic, _, m in _decoded(bag) if topic == "/imu/data"]
    in_ns = [st.sec * 1_000_000_000 + st.nanosec for st in imu]
    out_ns = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for *_, m in got]
    assert out_ns == in_ns
    assert [log for _, _, log, _ in got] == out_ns
