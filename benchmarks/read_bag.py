"""Reading speed of ROS 2 bags: one hour of an IMU at 200 Hz and wheel speeds at 100 Hz.

Writes ``--seconds`` of ``/imu/data`` (sensor_msgs/msg/Imu, 200 Hz), ``/vehicle/wheel_speeds``
(a vendor type, 100 Hz) and ``/tf``-like traffic no channel maps (``/other``, 500 Hz) as MCAP
(mcap-ros2's writer) and as a rosbag2 SQLite bag (rosbags' writer), reads each with
``sideslip.io.read`` and prints messages/s and the projected time for one hour (the target:
under 60 s on 2 cores; unmapped topics are not decoded).

    python benchmarks/read_bag.py --seconds 60
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import sideslip.io as sio

WHEELS = "std_msgs/Header header\nfloat32[4] speeds\n"
MAPPING = """[log]
vehicle = "stadtpilot-a6"
[channels.ax_mps2]
topic = "/imu/data"
field = "linear_acceleration.x"
[channels.ay_mps2]
topic = "/imu/data"
field = "linear_acceleration.y"
[channels.yaw_rate_radps]
topic = "/imu/data"
field = "angular_velocity.z"
""" + "".join(f'[channels.wheel_speed_{w}_mps]\ntopic = "/vehicle/wheel_speeds"\n'
              f'field = "speeds[{k}]"\n' for k, w in enumerate(("fl", "fr", "rl", "rr")))
TOPICS = {"/imu/data": ("sensor_msgs/msg/Imu", 200), "/vehicle/wheel_speeds":
          ("acme_msgs/msg/WheelSpeeds", 100), "/other": ("geometry_msgs/msg/Vector3Stamped", 500)}


def messages(seconds: float):  # noqa: ANN201
    out = []
    for topic, (_, hz) in TOPICS.items():
        for k in range(int(seconds * hz)):
            ns = 1_700_000_000_000_000_000 + k * 1_000_000_000 // hz
            hdr = {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": "base_link"}
            r = 0.3 * math.sin(0.2 * ns * 1e-9)
            msg = {"header": hdr}
            if topic == "/imu/data":
                msg |= {"linear_acceleration": {"x": 0.1, "y": 15 * r}, "angular_velocity": {"z": r}}
            elif topic == "/vehicle/wheel_speeds":
                msg |= {"speeds": [15.0, 15.1, 15.0, 15.1]}
            else:
                msg |= {"vector": {"x": r}}
            out.append((ns, topic, msg))
    return sorted(out, key=lambda m: m[0])


def main() -> None:
    from mcap_ros2._dynamic import serialize_dynamic
    from mcap_ros2.writer import Writer as McapWriter
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    ts = get_typestore(Stores.ROS2_HUMBLE)
    ts.register(get_types_from_msg(WHEELS, "acme_msgs/msg/WheelSpeeds"))
    defs = {ty: ts.generate_msgdef(ty, ros_version=2)[0] for ty, _ in TOPICS.values()}
    msgs = messages(args.seconds)
    per_hour = len(msgs) * 3600 / args.seconds
    mapped = sum(1 for _, t, _ in msgs if t != "/other")
    print(f"{len(msgs)} messages over {args.seconds:g} s ({mapped} on mapped topics); one hour: "
          f"{per_hour / 1e6:.2f} M")
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        (folder / "m.toml").write_text(MAPPING)
        with (folder / "b.mcap").open("wb") as f:
            w = McapWriter(f)
            schemas = {ty: w.register_msgdef(ty, text) for ty, text in defs.items()}
            for ns, topic, msg in msgs:
                w.write_message(topic, schemas[TOPICS[topic][0]], msg, log_time=ns,
                                publish_time=ns)
            w.finish()
        enc = {ty: serialize_dynamic(ty, text)[ty] for ty, text in defs.items()}
        with Writer(folder / "bag", version=9) as w2:
            conns = {t: w2.add_connection(t, ty, typestore=ts) for t, (ty, _) in TOPICS.items()}
            for ns, topic, msg in msgs:
                w2.write(conns[topic], ns, enc[TOPICS[topic][0]](msg))
        for name in ("b.mcap", "bag"):
            t0 = time.perf_counter()
            (rec,) = sio.read(folder / name, mapping=folder / "m.toml")
            dt = time.perf_counter() - t0
            print(f"{'MCAP' if name.endswith('mcap') else 'rosbag2 SQLite':15s} read in {dt:6.2f} s: "
                  f"{len(msgs) / dt / 1e3:6.1f} k messages/s; one hour in "
                  f"{per_hour / (len(msgs) / dt):5.1f} s (target < 60 s); {len(rec)} samples")


if __name__ == "__main__":
    main()
