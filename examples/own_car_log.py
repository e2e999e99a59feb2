"""Rewrite simulated logs into the shape of a foreign logger (the site's "Your own car in
five commands" runs on its output).

    python examples/own_car_log.py data/quick-seed7 drives/

reads the canonical Parquet logs that ``sideslip simulate`` wrote and writes one CSV per
recording as the logger of another car might: other column names, degrees and km/h, the yaw
rate clockwise-positive, the steering-wheel angle (not the road-wheel angle) with a zero
offset of ``STEER_WHEEL_OFFSET_DEG``, one vehicle speed instead of the four wheel speeds, and
no longitudinal acceleration. The first ``N_DAY1`` recordings go to ``drives/day1/`` (to
identify the car and train on), the others to ``drives/day2/``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pandas as pd

from sideslip.io import read
from sideslip.signals.derived import vehicle_speed
from sideslip.vehicle import get_vehicle

#: Zero offset of the logged steering-wheel angle, deg (what ``sideslip identify`` finds).
STEER_WHEEL_OFFSET_DEG = 12.0
#: Recordings written to day1/ (the rest to day2/).
N_DAY1 = 8


def rewrite(src: Path, out: Path) -> list[Path]:
    """Write the foreign-format CSVs of the logs in ``src`` under ``out``; their paths."""
    written = []
    for i, rec in enumerate(read(src)):
        car = get_vehicle(rec.meta.vehicle or "stadtpilot-a6")
        deg = 180.0 / math.pi
        table = pd.DataFrame({
            "Time": rec.t_s,
            "AccLat": rec["ay_mps2"],                                    # m/s², y left
            "YawRateCW": -rec["yaw_rate_radps"] * deg,                   # deg/s, clockwise +
            "SteerWheelAngle": rec["steer_angle_rad"] * car.steering_ratio * deg
                               + STEER_WHEEL_OFFSET_DEG,                 # deg at the wheel
            "VehSpeed": vehicle_speed(rec, car) * 3.6,                   # km/h
            "SlipAngle": rec["beta_ref_rad"] * deg,                      # deg, reference
        })
        day = out / ("day1" if i < N_DAY1 else "day2")
        day.mkdir(parents=True, exist_ok=True)
        path = day / f"{rec.meta.name}.csv"
        table.to_csv(path, index=False, float_format="%.6g")
        written.append(path)
    return written


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python examples/own_car_log.py SIMULATED_FOLDER OUT_FOLDER")
    paths = rewrite(Path(sys.argv[1]), Path(sys.argv[2]))
    print(f"wrote {len(paths)} CSV logs to {sys.argv[2]} (day1/: {N_DAY1}, "
          f"day2/: {len(paths) - N_DAY1})")
