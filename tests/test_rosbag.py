"""ROS 2 bags: a simulated drive written as MCAP (mcap-ros2's writer) and as a rosbag2 SQLite
bag (rosbags' writer), with standard messages (sensor_msgs/Imu, nav_msgs/Odometry) and two
vendor types no ROS distribution knows (tests/bus_logs.py), read back through the mapping.

The values must equal the drive's (float64 fields exactly, float32 wheel speeds within float32
rounding), the header stamps must be used where a message has one (the recorder's receive
times lag them by 3 ms), and ``sideslip evaluate`` must give the MAE of the drive's Parquet
file. Each broken input gives one line naming what is missing and what exists."""

from __future__ import annotations

import json
import re
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from tests.bus_logs import (
    LATENCY_NS,
    ROS_MAPPING,
    ROS_RESOLUTION,
    T0_S,
    canonical,
    drive,
    write_mcap,
    write_rosbag2,
)

import sideslip.io as sio
from sideslip.cli import main
from sideslip.errors import ReaderError

pytest.importorskip("mcap_ros2")
pytest.importorskip("rosbags")
KINDS = ("mcap", "rosbag2")


def _run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("ros")
    (d / "robot.toml").write_text(ROS_MAPPING)
    return {"mcap": write_mcap(d / "drive.mcap"), "rosbag2": write_rosbag2(d / "drive_bag"),
            "mapping": d / "robot.toml", "parquet": canonical(drive(), d / "drive.parquet")}


def _mapping(tmp_path: Path, old: str, new: str) -> Path:
    assert old in ROS_MAPPING
    (tmp_path / "m.toml").write_text(ROS_MAPPING.replace(old, new, 1))
    return tmp_path / "m.toml"


@pytest.mark.parametrize("kind", KINDS)
def test_each_bag_gives_the_drive_on_its_header_stamps(bags, kind):
    truth = drive()
    (rec,) = sio.read(bags[kind], mapping=bags["mapping"])
    assert len(rec) == len(truth)
    # header stamps: on the drive's own time base (receive times would lag by 3 ms)
    np.testing.assert_allclose(rec.t_s, truth.t_s, rtol=0, atol=1e-9)
    for ch in ("ax_mps2", "ay_mps2", "yaw_rate_radps", "steer_angle_rad", "vx_ref_mps",
               "vy_ref_mps", *ROS_RESOLUTION):
        tol = ROS_RESOLUTION.get(ch, 1e-12)
        assert np.max(np.abs(rec[ch] - truth[ch])) <= tol, ch
    assert int(dict(rec.meta.extra)["time_origin_ns"]) == int(T0_S * 1e9)
    assert ("time stamps: /imu/data: header stamps; /odom: header stamps; /vehicle/steering: "
            "log (receive) times; /vehicle/wheel_speeds: header stamps") in rec.meta.notes


def test_receive_times_on_request_and_frd_axes(bags, tmp_path):
    truth = drive()
    mp = _mapping(tmp_path, 'stamp = "header"', 'stamp = "log"')
    (rec,) = sio.read(bags["mcap"], mapping=mp)
    assert any("/imu/data (ay_mps2): log (receive) times" in n for n in rec.meta.notes)
    # the IMU's receive times lag its stamps: the steering (no header) starts the time base
    assert int(dict(rec.meta.extra)["time_origin_ns"]) == int(T0_S * 1e9)
    assert rec.t_s[0] == pytest.approx(LATENCY_NS * 1e-9, abs=1e-9)
    # an IMU in FRD axes: y and z flip, so ay and the yaw rate change sign, ax does not
    mp = _mapping(tmp_path, 'frame = "flu"', 'frame = "frd"')
    (frd,) = sio.read(bags["mcap"], mapping=mp)
    np.testing.assert_allclose(frd["ay_mps2"], -truth["ay_mps2"], atol=1e-12)
    np.testing.assert_allclose(frd["ax_mps2"], truth["ax_mps2"], atol=1e-12)


def test_evaluate_on_a_bag_gives_the_parquet_mae(bags, tmp_path):
    out = _run("info", bags["rosbag2"], "--mapping", bags["mapping"])
    assert out.exit_code == 0, out.output
    assert "signal rates as logged: ax_mps2 50 Hz" in out.output
    maes = {}
    for name, args in (("parquet", [bags["parquet"]]),
                       ("mcap", [bags["mcap"], "--mapping", bags["mapping"]]),
                       ("rosbag2", [bags["rosbag2"], "--mapping", bags["mapping"]])):
        j = tmp_path / f"{name}.json"
        res = _run("evaluate", "--observer", "kinematic", "--split", "all", *args, "--json", j)
        assert res.exit_code == 0, res.output
        maes[name] = json.loads(j.read_text())["scenarios"]["overall"]["mae_mrad"]
    # the bag's fields are float64 (wheel speeds float32) and β_ref is derived from its vx, vy
    # (the simulator's own β_ref was resampled from 100 Hz): equal within 1 µrad
    assert maes["mcap"] == pytest.approx(maes["parquet"], abs=1e-3)
    assert maes["rosbag2"] == pytest.approx(maes["parquet"], abs=1e-3)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(("old", "new", "expected"), [
    ('topic = "/odom"', 'topic = "/odometry"',
     r"no topic /odometry \(for vx_ref_mps\); close: /odom\. The bag has 4 topics: /imu/data "
     r"\(sensor_msgs/msg/Imu\), /odom \(nav_msgs/msg/Odometry\)"),
    ('field = "linear_acceleration.y"', 'field = "linear_accel.y"',
     r"topic /imu/data \(sensor_msgs/msg/Imu\) has no field 'linear_accel\.y' \(for ay_mps2\): "
     r"the message has no 'linear_accel'; did you mean 'linear_acceleration' or "
     r"'linear_acceleration_covariance'\? Its fields: header, orientation"),
    ('field = "twist.twist.linear.y"', 'field = "twist.twist.lateral"',
     r"'twist\.twist' has no 'lateral'.* Its fields: linear, angular"),
    ('field = "speeds[3]"', 'field = "speeds[4]"',
     r"field 'speeds' \(for wheel_speed_rr_mps\) has 4 elements, index \[4\] asked"),
    ('field = "linear_acceleration.x"', 'field = "header.frame_id"',
     r"field 'header\.frame_id' \(for ax_mps2\) is not a number \(str\)"),
])
def test_a_topic_or_field_that_is_not_there_gives_one_line(bags, tmp_path, kind, old, new,
                                                           expected):
    out = _run("info", bags[kind], "--mapping", _mapping(tmp_path, old, new))
    assert out.exit_code == 1
    assert re.search(expected, out.output), out.output
    assert len(out.output.strip().splitlines()) == 1, out.output


def test_a_bag_without_message_definitions(bags, tmp_path):
    from mcap.writer import Writer

    p = tmp_path / "nodefs.mcap"
    with p.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        sid = w.register_schema(name="sensor_msgs/msg/Imu", encoding="ros2msg", data=b"")
        cid = w.register_channel(topic="/imu/data", message_encoding="cdr", schema_id=sid)
        for k in range(3):
            w.add_message(channel_id=cid, log_time=k, publish_time=k, data=b"\x00\x01\x00\x00")
        w.finish()
    with pytest.raises(ReaderError, match=r"nodefs\.mcap: topic /imu/data carries no message "
                       r"definition \(schema 'sensor_msgs/msg/Imu' is empty\)"):
        sio.read(p, mapping=bags["mapping"])
    bag = write_rosbag2(tmp_path / "nodefs_bag")
    with sqlite3.connect(next(bag.glob("*.db3"))) as db:
        db.execute("DELETE FROM message_definitions")
    out = _run("info", bag, "--mapping", bags["mapping"])
    assert out.exit_code == 1 and len(out.output.strip().splitlines()) == 1
    assert "nodefs_bag: the bag carries no message definitions" in out.output


def test_truncated_bags_are_refused(bags, tmp_path):
    data = bags["mcap"].read_bytes()
    for keep in (0.3, 0.77, 0.999):
        cut = tmp_path / f"cut{keep}.mcap"
        cut.write_bytes(data[:int(len(data) * keep)])
        with pytest.raises(ReaderError, match=r"does not end with its closing magic bytes: it is "
                           "truncated"):
            sio.read(cut, mapping=bags["mapping"])
    # a SQLite bag that lost messages (a recorder killed before its last commit): fewer
    # messages than the metadata count
    bag = write_rosbag2(tmp_path / "lost_bag")
    with sqlite3.connect(next(bag.glob("*.db3"))) as db:
        db.execute("DELETE FROM messages WHERE id > 3000")
    out = _run("evaluate", "--observer", "kinematic", "--split", "all", bag, "--mapping",
               bags["mapping"])
    assert out.exit_code == 1 and len(out.output.strip().splitlines()) == 1, out.output
    assert re.search(r"lost_bag: topic /\S+: \d+ messages read, the bag's index says 1000: the "
                     "bag is truncated", out.output), out.output
    # a .db3 file cut in the middle
    cutdb = tmp_path / "cut.db3"
    cutdb.write_bytes(next(bags["rosbag2"].glob("*.db3")).read_bytes()[:40000])
    with pytest.raises(ReaderError, match=r"cut\.db3: (cannot open the rosbag2 bag|cannot read "
                       r"the bag's messages) \(corrupt or truncated\?\)"):
        sio.read(cutdb, mapping=bags["mapping"])


def test_mcap_messages_sliced_by_the_message_index_equal_the_readers(tmp_path):
    """The indexed path (only the mapped channels' messages sliced out of their chunks) gives
    every message of mcap's own reader, bytes, times and order per channel, over many chunks
    with other topics between them."""
    from mcap.reader import make_reader

    from sideslip.io.rosbag import _indexed_messages

    path = write_mcap(tmp_path / "small_chunks.mcap", chunk_size=2048)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and len(summary.chunk_indexes) > 20
        wanted = {cid: c.topic for cid, c in summary.channels.items()
                  if c.topic in ("/imu/data", "/vehicle/steering")}
        ours = list(_indexed_messages(f, summary.chunk_indexes, wanted))
        theirs = [(ch.id, m.log_time, m.data) for _, ch, m in
                  reader.iter_messages(topics=sorted(wanted.values()), log_time_order=False)]
    assert len(ours) == len(theirs) > 100
    for cid in wanted:
        assert [m for m in ours if m[0] == cid] == [m for m in theirs if m[0] == cid]
    (tmp_path / "robot.toml").write_text(ROS_MAPPING)
    small = sio.read(path, mapping=tmp_path / "robot.toml")
    one = sio.read(write_mcap(tmp_path / "one_chunk.mcap"), mapping=tmp_path / "robot.toml")
    for name in one[0].names:
        np.testing.assert_array_equal(small[0][name], one[0][name])
