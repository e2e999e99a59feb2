"""A simulated drive written as a car's CAN bus and a robot's ROS 2 bag record it.

The DBC (examples/can/car.dbc, written for these tests; copied into each test's folder and
parsed by cantools) has an IMU message with ax, ay and the yaw rate as a magnitude plus a
direction bit; the four wheel speeds in km/h on an extended, big-endian (Motorola) message;
the steering-wheel angle in degrees; a multiplexed reference message carrying vx (mux 0) and
vy (mux 1); a filler ID no channel maps; and SIDESLIP, the message ``sideslip live
--publish-message`` sends the estimate in. Every message is
sent at the drive's own time stamps (50 Hz), so that the values read back equal the drive's
within the encoding's resolution (:data:`RESOLUTION`, SI).
"""

from __future__ import annotations

import math
import re
from functools import cache
from pathlib import Path

import numpy as np

from sideslip.signals import Recording, RecordingMeta
from sideslip.vehicle.presets import STADTPILOT_A6

#: Absolute time of the drive's first sample (a CAN logger's epoch time stamps), s.
T0_S = 1_700_000_000.0

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
#: The DBC of the examples (examples/can/car.dbc): the test bus.
DBC_PATH = EXAMPLES / "can" / "car.dbc"

#: The encoding's resolution of each channel, SI (half an LSB is the rounding error).
RESOLUTION = {
    "ax_mps2": 0.001, "ay_mps2": 0.001, "yaw_rate_radps": math.radians(0.01),
    **{f"wheel_speed_{w}_mps": 0.01 / 3.6 for w in ("fl", "fr", "rl", "rr")},
    "steer_angle_rad": math.radians(0.1) / STADTPILOT_A6.steering_ratio,
    "vx_ref_mps": 0.001, "vy_ref_mps": 0.001,
}

#: The CAN mapping of the examples (examples/can/car.toml), as docs/logs.md shows it.
MAPPING = (EXAMPLES / "can" / "car.toml").read_text()


@cache
def drive() -> Recording:
    """20 s of simulated city driving at 50 Hz (the fixture of the low-excitation tests)."""
    from tests.test_validation_low_excitation import gentle_city_drive

    rec = gentle_city_drive()
    return rec.with_meta(name="drive")


def write_dbc(path: Path, ay_limit_mps2: float = 32.768) -> Path:
    """The DBC of the examples, with AccY's range [−``ay_limit_mps2``, ``ay_limit_mps2`` − 1
    LSB]."""
    text, n = re.subn(r"(SG_ AccY : .*?\[)[^]]*(\])",
                      rf"\g<1>{-ay_limit_mps2:g}|{ay_limit_mps2 - 0.001:g}\g<2>",
                      DBC_PATH.read_text())
    assert n == 1
    path.write_text(text)
    return path


def frames(rec: Recording, db, *, t0_s: float = T0_S):  # noqa: ANN001, ANN201
    """``(time, frame_id, extended, data)`` of the drive, in time order: every message at
    every sample, plus a filler message no channel maps."""
    ratio = STADTPILOT_A6.steering_ratio
    imu, whl, st, ref, fill = (db.get_message_by_name(n)
                               for n in ("IMU_1", "WHEELS", "STEER", "REF", "FILLER"))
    ay_sig = imu.get_signal_by_name("AccY")
    out = []
    for i in range(len(rec)):
        t = t0_s + float(rec.t_s[i])
        r_dps = math.degrees(rec["yaw_rate_radps"][i])
        ay = float(np.clip(rec["ay_mps2"][i], ay_sig.minimum, ay_sig.maximum))
        out.append((t, imu, {"AccX": rec["ax_mps2"][i], "AccY": ay, "YawRateMag": abs(r_dps),
                             "YawRateSign": int(r_dps < 0)}))
        out.append((t, whl, {f"WhlSpd{w.upper()}": rec[f"wheel_speed_{w}_mps"][i] * 3.6
                             for w in ("fl", "fr", "rl", "rr")}))
        out.append((t, st, {"SteerWheelAngle": math.degrees(rec["steer_angle_rad"][i]) * ratio}))
        out.append((t, ref, {"RefMux": 0, "VelX": rec["vx_ref_mps"][i]}))
        out.append((t, ref, {"RefMux": 1, "VelY": rec["vy_ref_mps"][i]}))
        out.append((t, fill, {"Counter": i % 256}))
    return [(t, m.frame_id, m.is_extended_frame, m.encode(v)) for t, m, v in out]


def write_can_log(path: Path, rec: Recording | None = None, *, dbc: Path | None = None,
                  extra: list | None = None) -> Path:
    """The drive as a CAN log in the format of ``path``'s suffix (candump .log, .asc, .blf),
    written by python-can's writer; ``extra`` frames ``(t, id, extended, data)`` are added."""
    import can
    import cantools

    rec = drive() if rec is None else rec
    db = cantools.database.load_file(str(dbc or write_dbc(path.parent / "car.dbc")))
    fr = sorted(frames(rec, db) + list(extra or []), key=lambda f: f[0])
    writer = {".log": can.CanutilsLogWriter, ".asc": can.ASCWriter,
              ".blf": can.BLFWriter}[path.suffix]
    w = writer(str(path))
    for t, fid, ext, data in fr:
        w.on_message_received(can.Message(timestamp=t, arbitration_id=fid, is_extended_id=ext,
                                          data=data, channel=0))
    w.stop()
    return path


def replay(path: Path, channel: str, *, listeners: int = 1, skip=None):  # noqa: ANN001, ANN201
    """A started thread that sends the frames of the CAN log ``path`` on python-can's
    ``virtual`` bus ``channel``, as fast as it can, each with its own time stamp (the sending
    bus has ``preserve_timestamps``: a virtual bus stamps a frame with the time it is sent
    otherwise); it starts once ``listeners`` other buses are open on the channel. ``skip(msg)``
    true: the frame is not sent."""
    import threading
    import time

    import can
    from can.interfaces import virtual

    def run() -> None:
        bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        try:
            deadline = time.monotonic() + 30.0
            while len(virtual.channels.get(channel, ())) < listeners + 1:
                assert time.monotonic() < deadline, "no one listens on the virtual bus"
                time.sleep(0.002)
            for msg in can.LogReader(str(path)):
                if skip is None or not skip(msg):
                    bus.send(msg)
        finally:
            bus.shutdown()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def write_mapping(folder: Path, text: str = MAPPING) -> Path:
    (folder / "car.toml").write_text(text)
    return folder / "car.toml"


def canonical(rec: Recording, path: Path) -> Path:
    """The drive as our canonical Parquet file."""
    from sideslip.io import write_canonical

    write_canonical(rec, path)
    return path


# ---------------------------------------------------------------------- ROS 2
#: A vendor's wheel-speed message (float32, m/s) and steering report (no header, degrees at
#: the steering wheel): types no ROS distribution knows.
WHEEL_SPEEDS_MSG = "std_msgs/Header header\nfloat32[4] speeds\n"
STEERING_MSG = "float64 steering_wheel_angle\nuint8 status\n"
CUSTOM_TYPES = {"acme_msgs/msg/WheelSpeeds": WHEEL_SPEEDS_MSG,
                "acme_msgs/msg/SteeringReport": STEERING_MSG}
TOPICS = {"/imu/data": "sensor_msgs/msg/Imu", "/odom": "nav_msgs/msg/Odometry",
          "/vehicle/wheel_speeds": "acme_msgs/msg/WheelSpeeds",
          "/vehicle/steering": "acme_msgs/msg/SteeringReport"}
#: Receive latency of the recorder for messages with a header: the header stamps are read.
LATENCY_NS = 3_000_000
#: What the bag's encoding changes: float32 wheel speeds (float64 everywhere else).
ROS_RESOLUTION = {**{f"wheel_speed_{w}_mps": 2e-6 for w in ("fl", "fr", "rl", "rr")}}

#: The ROS 2 mapping of the examples (examples/ros2/robot.toml), as docs/logs.md shows it.
ROS_MAPPING = (EXAMPLES / "ros2" / "robot.toml").read_text()


def typestore():  # noqa: ANN201
    """rosbags' ROS 2 Humble types with the vendor types registered (for the writers only)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    for name, text in CUSTOM_TYPES.items():
        ts.register(get_types_from_msg(text, name))
    return ts


def msgdefs() -> dict[str, str]:
    """Each topic's type and its full ROS 2 message definition (dependencies appended)."""
    ts = typestore()
    return {ty: ts.generate_msgdef(ty, ros_version=2)[0] for ty in TOPICS.values()}


def ros_messages(rec: Recording, t0_ns: int = int(T0_S * 1e9)):  # noqa: ANN201
    """``(topic, log_time_ns, message dict)`` of the drive, in time order."""
    ratio = STADTPILOT_A6.steering_ratio
    out = []
    for i in range(len(rec)):
        ns = t0_ns + round(float(rec.t_s[i]) * 1e9)
        hdr = {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000},
               "frame_id": "base_link"}
        log = ns + LATENCY_NS
        out.append(("/imu/data", log, {
            "header": hdr, "orientation": {"w": 1.0},
            "linear_acceleration": {"x": rec["ax_mps2"][i], "y": rec["ay_mps2"][i], "z": 9.81},
            "angular_velocity": {"z": rec["yaw_rate_radps"][i]}}))
        out.append(("/odom", log, {
            "header": {**hdr, "frame_id": "odom"}, "child_frame_id": "base_link",
            "twist": {"twist": {"linear": {"x": rec["vx_ref_mps"][i],
                                           "y": rec["vy_ref_mps"][i]}}}}))
        out.append(("/vehicle/wheel_speeds", log, {
            "header": hdr, "speeds": [float(rec[f"wheel_speed_{w}_mps"][i])
                                      for w in ("fl", "fr", "rl", "rr")]}))
        out.append(("/vehicle/steering", ns, {
            "steering_wheel_angle": math.degrees(rec["steer_angle_rad"][i]) * ratio,
            "status": 1}))
    return sorted(out, key=lambda m: m[1])


def write_mcap(path: Path, rec: Recording | None = None, chunk_size: int = 1 << 20) -> Path:
    """The drive as an MCAP file, written by mcap-ros2's writer (schemas in the file)."""
    from mcap_ros2.writer import Writer

    defs = msgdefs()
    with path.open("wb") as f:
        w = Writer(f, chunk_size=chunk_size)
        schemas = {ty: w.register_msgdef(ty, d) for ty, d in defs.items()}
        for topic, log_ns, msg in ros_messages(drive() if rec is None else rec):
            w.write_message(topic, schemas[TOPICS[topic]], msg, log_time=log_ns,
                            publish_time=log_ns)
        w.finish()
    return path


def write_rosbag2(path: Path, rec: Recording | None = None) -> Path:
    """The drive as a rosbag2 SQLite bag (a folder), written by rosbags' writer; the messages
    are CDR-serialised by mcap-ros2 from the same definitions."""
    from mcap_ros2._dynamic import serialize_dynamic
    from rosbags.rosbag2 import Writer

    ts, defs = typestore(), msgdefs()
    encoders = {ty: serialize_dynamic(ty, d)[ty] for ty, d in defs.items()}
    with Writer(path, version=9) as w:
        conns = {t: w.add_connection(t, ty, typestore=ts) for t, ty in TOPICS.items()}
        for topic, log_ns, msg in ros_messages(drive() if rec is None else rec):
            w.write(conns[topic], log_ns, encoders[TOPICS[topic]](msg))
    return path


__all__ = ["DBC_PATH", "EXAMPLES", "MAPPING", "RESOLUTION", "ROS_MAPPING", "ROS_RESOLUTION", "T0_S", "TOPICS",
           "RecordingMeta", "canonical", "drive", "frames", "msgdefs", "replay", "ros_messages",
           "write_can_log", "write_dbc", "write_mapping", "write_mcap", "write_rosbag2"]
