"""Run an exported ONNX file over a raw log, sample by sample, as a car's computer would.

    python examples/stream_onnx.py my_car.onnx drives/day2 --mapping my_car.toml \
        --vehicle car.toml --out beta_stream.csv

reads the log as ``sideslip estimate`` reads it (``sideslip.io.load``: the mapping's units and
signs, resampled to the observers' 50 Hz, and the vehicle file's calibration — its steering
zero offset — applied by the reader), feeds every sample to the file through ``OnnxStepper``
with the input monitor beside it, and writes the columns of ``sideslip estimate --out F.csv``
(``recording, t_s, beta_hat_rad, sigma_rad, valid``). Nothing here touches a channel: the
numbers are those of ``sideslip estimate --model`` on the same log (docs/deployment.md).
"""

from __future__ import annotations

import argparse

import pandas as pd

import sideslip.io
from sideslip.export import OnnxStepper


def stream(model: str, log: str, mapping: str | None, vehicle: str | None) -> pd.DataFrame:
    """β̂, σ and validity of every sample of ``log``, stepped one sample at a time."""
    stepper = OnnxStepper(model, monitor=True)
    rows = []
    for rec in sideslip.io.load(log, mapping=mapping, vehicle=vehicle):
        stepper.reset()  # a new drive: zero states, warm-up count 0
        for sample in rec.samples():
            beta = stepper.step(sample)
            rows.append((rec.meta.name, sample["t_s"], beta, stepper.sigma_rad, stepper.valid))
    return pd.DataFrame(rows, columns=["recording", "t_s", "beta_hat_rad", "sigma_rad", "valid"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("model", help="the exported file (sideslip export --format onnx)")
    p.add_argument("log", help="a log file or a folder of logs")
    p.add_argument("--mapping", help="the log's mapping file (TOML)")
    p.add_argument("--vehicle", help="the vehicle file (sideslip identify --out) or a preset")
    p.add_argument("--out", required=True, help="the CSV file to write")
    a = p.parse_args()
    table = stream(a.model, a.log, a.mapping, a.vehicle)
    table.to_csv(a.out, index=False)
    print(f"wrote {a.out}: {len(table)} samples, {int(table['valid'].sum())} valid")


if __name__ == "__main__":
    main()
