"""Latency of ``sideslip live``: from a frame's arrival to the estimate it goes into.

A simulated drive (20 s, tests/bus_logs.py) is sent as a car's bus would carry it: the mapped
messages at 50 Hz, each at its own phase in the period (IMU +0.4 ms, wheels +1.3 ms, steering
+2.9 ms, the reference +4.1 ms), and an unmapped message at 1 kHz as the rest of the bus load
(1250 frames/s, a third of a 500 kbit/s bus). A thread replays it on python-can's ``virtual``
bus in real time (``--speed``), each frame with its own time stamp; ``sideslip live`` runs on
the bus through :func:`sideslip.commands.live.live`, as the command does, with the MCAP output
(streamed), the estimate published as a CAN message and each step's terminal line formatted
(written to /dev/null).

Per estimate it prints (median, P99 over the steps, wall clock, ``time.perf_counter``):

* **closing frame → CAN message**: from the arrival (``bus.recv`` returning) of the frame that
  closes the tick (the first stamped after it) to the estimate's CAN message having been sent
  (the first output);
* **closing frame → all outputs**: to the estimate having gone to every output (CAN message,
  MCAP, terminal line): the processing of ``sideslip live``;
* **newest input → all outputs**: from the arrival of the newest frame whose value went into
  the estimate: the processing plus the wait for the closing frame (sample and hold on the
  frames' own clock: the next frame of the bus, here ≤ 1 ms).

and, as the reference, the observer's monitored step alone (``Monitored.step`` on the same
samples, what ``sideslip estimate`` computes per sample), with the ratio. The replaying thread
shares the process (and the GIL) with the loop, which a real bus's frames, queued by the
kernel, do not; on a machine shared with other jobs, scheduling delays are included.

    python benchmarks/live_latency.py [--observer ekf-dbm | --model M] [--speeds 1,1000]

Speed 1 is the figure of a car; 1000 replays as fast as the loop takes the frames (they queue),
which leaves out the cost of waking up for each frame (on a virtual machine a large part).
"""

from __future__ import annotations

import argparse
import io
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import can  # noqa: E402
import cantools  # noqa: E402
from can.interfaces import virtual  # noqa: E402
from tests.bus_logs import T0_S, drive, frames, write_dbc, write_mapping  # noqa: E402

from sideslip.commands.live import LiveStep, format_step, live, live_estimator  # noqa: E402
from sideslip.signals.calibration import apply_steer_offset_sample  # noqa: E402

#: Phase of each mapped message in the 20 ms period, s.
PHASE_S = {"IMU_1": 0.4e-3, "WHEELS": 1.3e-3, "STEER": 2.9e-3, "REF": 4.1e-3}
#: The unmapped rest of the bus load: one message at this rate, Hz.
LOAD_HZ = 1000.0


def bus_frames(dbc: Path) -> list[can.Message]:
    """The drive's frames at their messages' phases, with the unmapped load, in time order."""
    db = cantools.database.load_file(str(dbc))
    phase = {db.get_message_by_name(n).frame_id: p for n, p in PHASE_S.items()}
    filler = db.get_message_by_name("FILLER")
    out = [can.Message(timestamp=t + phase[fid], arbitration_id=fid, is_extended_id=ext,
                       data=data)
           for t, fid, ext, data in frames(drive(), db) if fid in phase]
    n_load = int(round(drive().duration_s * LOAD_HZ))
    out += [can.Message(timestamp=T0_S + (k + 0.5) / LOAD_HZ, arbitration_id=filler.frame_id,
                        data=filler.encode({"Counter": k % 256})) for k in range(n_load)]
    return sorted(out, key=lambda m: m.timestamp)


def replay(messages: list[can.Message], channel: str, speed: float) -> threading.Thread:
    """A started thread that sends ``messages`` on the virtual bus at their time stamps'
    pace (``speed`` × real time), once the live bus listens."""
    def run() -> None:
        bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        while len(virtual.channels.get(channel, ())) < 2:
            time.sleep(0.001)
        start = time.perf_counter()
        t0 = messages[0].timestamp
        for m in messages:
            wait = (m.timestamp - t0) / speed - (time.perf_counter() - start)
            if wait > 0:
                time.sleep(wait)
            bus.send(m)
        bus.shutdown()

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


class TimedBus:
    """A python-can bus that notes when each frame arrived (``recv`` returned it)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.arrived: list[float] = []
        self.sent_at = 0.0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        m = self.bus.recv(timeout)
        if m is not None:
            self.arrived.append(time.perf_counter())
        return m

    def send(self, msg: can.Message) -> None:
        self.bus.send(msg)
        self.sent_at = time.perf_counter()

    def shutdown(self) -> None:
        self.bus.shutdown()


def percentiles_us(x: list[float]) -> tuple[float, float]:
    a = np.asarray(x) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def measure(source: dict, speed: float) -> tuple[dict[str, list[float]], str]:
    """The latencies of one replay at ``speed`` × real time, and a line about the run."""
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        dbc = write_dbc(d / "car.dbc")
        mapping = write_mapping(d)
        msgs = bus_frames(dbc)
        channel = f"live-latency-{speed:g}"
        bus = TimedBus(can.Bus(interface="virtual", channel=channel))
        out: dict[str, list[float]] = {"closing frame -> CAN message": [],
                                       "closing frame -> all outputs": [],
                                       "newest input -> all outputs": []}
        to_can, closing, newest = out.values()
        sink = io.StringIO()

        def on_step(step: LiveStep) -> None:
            sink.write(format_step(step))
            sink.write("\n")
            now = time.perf_counter()
            to_can.append(bus.sent_at - bus.arrived[-1])
            closing.append(now - bus.arrived[-1])
            newest.append(now - bus.arrived[step.tick.newest_frame - 1])
            if sink.tell() > 1 << 16:
                sink.seek(0)
                sink.truncate()

        th = replay(msgs, channel, speed)
        t = time.perf_counter()
        run = live(f"virtual:{channel}", mapping=mapping, **source, out_path=d / "beta.mcap",
                   publish_message="SIDESLIP",
                   publish_signals="beta=Beta,sigma=BetaSigma,valid=BetaValid",
                   max_frames=len(msgs), on_step=on_step, bus=bus)
        wall = time.perf_counter() - t
        th.join()
        bus.shutdown()
        # the reference: the monitored observer's step alone, on the same samples
        est = live_estimator(mapping, **source)
        ticks = [tk for m in msgs for tk in est.sampler.push(m)] + est.sampler.flush()
        obs, vehicle = est.observer, est.observer.vehicle
        samples = [apply_steer_offset_sample(tk.sample, vehicle) for tk in ticks]
        obs.reset()
        step_s = out.setdefault("reference: observer step", [])
        for smp in samples:
            t0 = time.perf_counter()
            obs.step(smp)
            step_s.append(time.perf_counter() - t0)
    line = (f"{run.n_frames} frames ({len(msgs) / drive().duration_s:.0f}/s) replayed at "
            f"{speed:g}x real time in {wall:.1f} s; {run.n_steps} estimates of "
            f"{obs.name} ({run.n_invalid} invalid), CAN message + MCAP + line per step")
    return out, line


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--observer", default="ekf-dbm")
    ap.add_argument("--model", default=None, help="a trained artifact instead of --observer")
    ap.add_argument("--speeds", default="1,1000",
                    help="replay speeds (1: real time; 1000: as fast as the loop takes them)")
    args = ap.parse_args()
    source = ({"model": args.model} if args.model else {"observer_name": args.observer})
    for speed in (float(x) for x in args.speeds.split(",")):
        out, line = measure(source, speed)
        print(line)
        ref = out.pop("reference: observer step")
        ref_med, ref_p99 = percentiles_us(ref)
        for what, xs in out.items():
            med, p99 = percentiles_us(xs)
            print(f"  {what:29s} median {med:8.1f} µs  P99 {p99:8.1f} µs   "
                  f"({med / ref_med:5.1f}x / {p99 / ref_p99:5.1f}x the observer step)")
        print(f"  {'reference: observer step':29s} median {ref_med:8.1f} µs  P99 {ref_p99:8.1f} "
              f"µs   (Monitored.step alone, {statistics.fmean(ref) * 1e6:.1f} µs mean)")


if __name__ == "__main__":
    main()
