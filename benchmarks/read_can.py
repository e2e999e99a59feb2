"""Reading speed of CAN logs: a 500 kbit/s bus at half load, a few IDs mapped.

A classic CAN frame with 8 data bytes is about 125 bits on the wire (with stuffing), so a
500 kbit/s bus at half load carries 2000 frames/s: 7.2 M frames in one hour. This script writes
``--seconds`` of such a bus (40 IDs at 10-100 Hz and a 1 kHz one filling the load; three of
them, IMU, wheel speeds and steering at 100 Hz, mapped to 8 channels) as candump, ASC and BLF
with python-can's writers, reads each with ``sideslip.io.read`` and prints frames/s, the
projected time for 7.2 M frames (the target: under 60 s on 2 cores) and the peak memory of the
read (tracemalloc, second pass), which grows with the mapped values, not with the frames.

    python benchmarks/read_can.py --seconds 120
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
import tracemalloc
import warnings
from pathlib import Path

import can
import cantools
import numpy as np

import sideslip.io as sio

FRAMES_PER_HOUR = 7_200_000

DBC = """VERSION ""
NS_ :
BS_:
BU_: ESP
BO_ 257 IMU: 8 ESP
 SG_ AccX : 0|16@1- (0.001,0) [-32.768|32.767] "m/s^2" ESP
 SG_ AccY : 16|16@1- (0.001,0) [-32.768|32.767] "m/s^2" ESP
 SG_ YawRate : 32|16@1- (0.01,0) [-327.68|327.67] "deg/s" ESP
BO_ 513 WHEELS: 8 ESP
 SG_ FL : 0|16@1+ (0.01,0) [0|655.35] "km/h" ESP
 SG_ FR : 16|16@1+ (0.01,0) [0|655.35] "km/h" ESP
 SG_ RL : 32|16@1+ (0.01,0) [0|655.35] "km/h" ESP
 SG_ RR : 48|16@1+ (0.01,0) [0|655.35] "km/h" ESP
BO_ 769 STEER: 8 ESP
 SG_ SWA : 0|16@1- (0.1,0) [-3276.8|3276.7] "deg" ESP
"""

MAPPING = """[log]
vehicle = "stadtpilot-a6"
dbc = "bus.dbc"
[channels.ax_mps2]
signal = "AccX"
[channels.ay_mps2]
signal = "AccY"
[channels.yaw_rate_radps]
signal = "YawRate"
[channels.wheel_speed_fl_mps]
signal = "FL"
[channels.wheel_speed_fr_mps]
signal = "FR"
[channels.wheel_speed_rl_mps]
signal = "RL"
[channels.wheel_speed_rr_mps]
signal = "RR"
[channels.steer_angle_rad]
signal = "SWA"
steering_wheel = true
"""


def bus_frames(seconds: float) -> list[tuple[float, int, bytes]]:
    """``(t, id, data)`` of the bus in time order: the mapped messages at 100 Hz (a steady
    circle at 15 m/s), 40 unmapped IDs at 10-100 Hz and one at 1 kHz (about 2000 frames/s)."""
    db = cantools.database.load_string(DBC)
    imu, whl, st = (db.get_message_by_name(n) for n in ("IMU", "WHEELS", "STEER"))
    rng = np.random.default_rng(0)
    out: list[tuple[float, int, bytes]] = []
    t100 = np.arange(0.0, seconds, 0.01)
    for t in t100:
        r = 0.3 * math.sin(0.2 * t)
        out.append((t, imu.frame_id, imu.encode({"AccX": 0.1, "AccY": 15 * r,
                                                 "YawRate": math.degrees(r)})))
        out.append((t + 0.001, whl.frame_id, whl.encode({"FL": 54.0, "FR": 54.2, "RL": 54.0,
                                                         "RR": 54.2})))
        out.append((t + 0.002, st.frame_id, st.encode({"SWA": math.degrees(r * 2.7 / 15) * 15.8})))
    rates = rng.choice([10, 20, 25, 50, 100], size=40)
    for i, hz in enumerate(rates):
        for t in np.arange(rng.uniform(0, 0.01), seconds, 1.0 / hz):
            out.append((float(t), 0x400 + i, rng.bytes(8)))
    n_fill = int(2000 * seconds) - len(out)
    for t in np.sort(rng.uniform(0, seconds, max(n_fill, 0))):
        out.append((float(t), 0x7F0, rng.bytes(8)))
    out.sort(key=lambda f: f[0])
    return out


def write(path: Path, frames: list[tuple[float, int, bytes]]) -> None:
    w = {".log": can.CanutilsLogWriter, ".asc": can.ASCWriter, ".blf": can.BLFWriter}[path.suffix]
    writer = w(str(path))
    t0 = 1_700_000_000.0
    for t, fid, data in frames:
        writer.on_message_received(can.Message(timestamp=t0 + t, arbitration_id=fid, data=data,
                                               is_extended_id=False, channel=0))
    writer.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0, help="bus time to generate, s")
    ap.add_argument("--formats", default=".log,.asc,.blf")
    args = ap.parse_args()
    frames = bus_frames(args.seconds)
    print(f"{len(frames)} frames over {args.seconds:g} s ({len(frames) / args.seconds:.0f} "
          f"frames/s; 3 of 42 IDs mapped, {3 * 100 * args.seconds:.0f} mapped frames)")
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        (folder / "bus.dbc").write_text(DBC)
        (folder / "bus.toml").write_text(MAPPING)
        for fmt in args.formats.split(","):
            log = folder / f"bus{fmt}"
            write(log, frames)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t0 = time.perf_counter()
                (rec,) = sio.read(log, mapping=folder / "bus.toml")
                dt = time.perf_counter() - t0
                tracemalloc.start()
                sio.read(log, mapping=folder / "bus.toml")
                _, peak = tracemalloc.get_traced_memory()
                tracemalloc.stop()
            rate = len(frames) / dt
            print(f"{fmt:5s} {log.stat().st_size / 1e6:7.1f} MB  read in {dt:6.2f} s: "
                  f"{rate / 1e3:7.0f} k frames/s; 7.2 M frames (1 h) in "
                  f"{FRAMES_PER_HOUR / rate:5.1f} s (target < 60 s); peak memory "
                  f"{peak / 1e6:6.1f} MB for {len(rec)} samples of {len(rec.names)} channels")


if __name__ == "__main__":
    main()
