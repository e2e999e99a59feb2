"""``sideslip live``: a simulated drive's CAN log (tests/bus_logs.py) replayed on python-can's
``virtual`` bus at its own time stamps gives the estimates and validity of ``sideslip estimate``
on the log; a signal that stops is flagged within its stated age limit; the estimate can be
sent on the bus as a DBC message; Ctrl-C closes the MCAP file."""

from __future__ import annotations

import itertools
import math
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from tests.bus_logs import T0_S, replay, write_can_log, write_dbc, write_mapping

from sideslip.cli import main

can = pytest.importorskip("can")
cantools = pytest.importorskip("cantools")
pytest.importorskip("mcap_ros2")

PERIOD_S = 0.02
_channels = (f"sideslip-test-{k}" for k in itertools.count())


def _decoded(path: Path) -> list:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [m for _, _, _, m in reader.iter_decoded_messages()]


def _columns(path: Path) -> dict[str, np.ndarray]:
    got = _decoded(path)
    return {"ns": np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                            for m in got]),
            "beta": np.array([m.beta_rad for m in got]),
            "sigma": np.array([m.sigma_rad for m in got]),
            "valid": np.array([m.valid for m in got])}


@pytest.fixture(scope="module")
def bus(tmp_path_factory: pytest.TempPathFactory) -> dict:
    d = tmp_path_factory.mktemp("live")
    dbc = write_dbc(d / "car.dbc")
    log = write_can_log(d / "drive.log", dbc=dbc)
    return {"dir": d, "mapping": write_mapping(d), "log": log,
            "frames": list(can.LogReader(str(log)))}


def _live(bus: dict, *args: object, skip=None, listen: bool = False):  # noqa: ANN001, ANN202
    """``sideslip live`` on a fresh virtual channel while the log is replayed on it; with
    ``listen`` also the frames another node of the bus received."""
    channel = next(_channels)
    other = can.Bus(interface="virtual", channel=channel) if listen else None
    thread = replay(bus["log"], channel, listeners=2 if listen else 1, skip=skip)
    n = sum(1 for m in bus["frames"] if skip is None or not skip(m))
    res = CliRunner().invoke(main, ["live", "--can", f"virtual:{channel}", "--mapping",
                                    str(bus["mapping"]), "--max-frames", str(n),
                                    *map(str, args)])
    thread.join(10)
    heard = []
    if other is not None:
        while (m := other.recv(0)) is not None:
            heard.append(m)
        other.shutdown()
    return res, heard


def _model_with_steer_offset(d: Path) -> list[str]:
    """``--model`` (an EKF on a car whose steering zero is 0.6° off) and ``--vehicle``."""
    from sideslip.observers import make_observer
    from sideslip.vehicle.presets import STADTPILOT_A6

    car = STADTPILOT_A6.replace(name="a6-offset", steer_offset_rad=math.radians(0.6))
    car.to_toml(d / "a6-offset.toml")
    make_observer("ekf-dbm", car).save(d / "ekf.sideslip")
    return ["--model", str(d / "ekf.sideslip"), "--vehicle", str(d / "a6-offset.toml")]


@pytest.mark.parametrize("source", ["ekf-dbm", "model"])
def test_live_on_the_virtual_bus_gives_the_estimates_of_estimate(bus, source):
    d = bus["dir"]
    args = (["--observer", "ekf-dbm"] if source == "ekf-dbm"
            else _model_with_steer_offset(d))
    ref = CliRunner().invoke(main, ["estimate", *args, str(bus["log"]), "--mapping",
                                    str(bus["mapping"]), "--out", str(d / f"est-{source}.mcap")])
    assert ref.exit_code == 0, ref.output
    out = d / f"live-{source}.mcap"
    res, heard = _live(bus, *args, "--out", out, "--publish-message", "SIDESLIP",
                       "--publish-signals", "beta=Beta,sigma=BetaSigma,valid=BetaValid",
                       listen=True)
    assert res.exit_code == 0, res.output
    want, got = _columns(d / f"est-{source}.mcap"), _columns(out)
    # the same samples at the same stamps: the replayed frames kept their time stamps
    assert len(got["ns"]) == len(want["ns"]) == 1000
    assert np.array_equal(got["ns"], want["ns"])
    assert round(T0_S * 1e9) == got["ns"][0]
    # the log reader interpolates onto its grid, the bus holds the frames' values: the inputs
    # differ by ~1e-5 of an LSB (candump's µs stamps), far inside the encoding's resolution
    assert np.max(np.abs(got["beta"] - want["beta"])) < 1e-6
    np.testing.assert_allclose(got["sigma"], want["sigma"], rtol=0, atol=1e-6)
    assert np.array_equal(got["valid"], want["valid"])
    assert 0 < np.count_nonzero(~got["valid"]) < len(got["valid"])  # the flags are exercised
    # one line per step (stdout is not a terminal here), then the summary
    lines = [ln for ln in res.output.splitlines() if ln.startswith("t = ")]
    assert len(lines) == 1000 and lines[0].startswith("t =     0.000 s  β̂ = ")
    assert f"{np.count_nonzero(~got['valid'])} invalid" in res.output
    # the age limits are stated once the rates are known
    assert "age limits: ax_mps2 0.100 s (50 Hz), ay_mps2 0.100 s (50 Hz)" in res.output
    # the estimate sent on the bus as the DBC's SIDESLIP message, in degrees at 0.001°
    db = cantools.database.load_file(str(d / "car.dbc"))
    msg = db.get_message_by_name("SIDESLIP")
    sent = [msg.decode(m.data) for m in heard if m.arbitration_id == msg.frame_id]
    assert len(sent) == 1000
    beta_deg = np.degrees(got["beta"])
    assert np.max(np.abs(np.array([s["Beta"] for s in sent]) - beta_deg)) <= 0.0005 + 1e-9
    assert np.array_equal(np.array([s["BetaValid"] for s in sent]) == 1, got["valid"])


def _estimator(bus: dict, **kw):  # noqa: ANN003, ANN202
    from sideslip.commands.live import live_estimator

    return live_estimator(bus["mapping"], observer_name="kinematic", **kw)


STEER_ID = 0x301


def _first_stale(steps, channel: str):  # noqa: ANN001, ANN202
    return next(s for s in steps if any(st.channel == channel for st in s.tick.stale))


def test_a_signal_that_stops_is_flagged_within_its_stated_age_limit(bus):
    from sideslip.commands.live import format_step

    full = list(_estimator(bus).run(bus["frames"]))
    cut = [m for m in bus["frames"]
           if not (m.arbitration_id == STEER_ID and m.timestamp > T0_S + 10.0 + 1e-3)]
    est = _estimator(bus)
    steps = list(est.run(cut))
    assert len(steps) == len(full) == 1000
    last = max(m.timestamp for m in cut if m.arbitration_id == STEER_ID) - T0_S
    # 50 Hz: 3 periods are 0.06 s, below the 0.1 s floor
    limit = est.sampler.age_limit("steer_angle_rad")
    assert limit == pytest.approx(0.1)
    first = _first_stale(steps, "steer_angle_rad")
    assert last + limit < first.t_s <= last + limit + PERIOD_S + 1e-9
    (st,) = first.tick.stale
    assert st.age_s == pytest.approx(first.t_s - last) and st.limit_s == limit
    assert re.search(r"INVALID: stale steer_angle_rad 0\.1\d\d s old \(limit 0\.100 s\)",
                     format_step(first))
    # every step from then on is invalid; before, the verdicts are the full log's
    k = first.tick.k
    assert not any(s.valid for s in steps[k:])
    assert [s.valid for s in steps[:k]] == [s.valid for s in full[:k]]
    assert all(s.tick.stale[0].channel == "steer_angle_rad" for s in steps[k:])
    # a stated limit instead of the rule
    est = _estimator(bus, max_age_s={"steer_angle_rad": 0.5})
    first = _first_stale(list(est.run(cut)), "steer_angle_rad")
    assert last + 0.5 < first.t_s <= last + 0.5 + PERIOD_S + 1e-9


def test_the_age_limit_follows_the_signals_own_rate(bus):
    # the steering sent at 10 Hz: 3 of its periods (0.3 s); never stale while it comes
    slow = [m for m in bus["frames"] if m.arbitration_id != STEER_ID
            or round((m.timestamp - T0_S) / PERIOD_S) % 5 == 0]
    est = _estimator(bus)
    steps = list(est.run(slow))
    assert est.sampler.age_limit("steer_angle_rad") == pytest.approx(0.3)
    assert est.sampler.age_limit("ay_mps2") == pytest.approx(0.1)
    assert not any(s.tick.stale for s in steps)
    assert "steer_angle_rad 0.300 s (10 Hz)" in est.sampler.describe_limits()


def test_a_value_at_its_dbc_limit_makes_the_step_invalid(tmp_path):
    from sideslip.commands.live import live_estimator

    dbc = write_dbc(tmp_path / "car.dbc", ay_limit_mps2=2.0)
    log = write_can_log(tmp_path / "clip.log", dbc=dbc)
    est = live_estimator(write_mapping(tmp_path), observer_name="kinematic")
    steps = list(est.run(can.LogReader(str(log))))
    clipped = [s for s in steps if s.tick.clipped]
    assert clipped and all(not s.valid and s.tick.clipped == ("ay_mps2",) for s in clipped)
    assert "ay_mps2 at its DBC range limit" in clipped[0].reasons()


@pytest.mark.parametrize(("args", "expected"), [
    (["--can", "can0"], r"--can 'can0': give INTERFACE:CHANNEL"),
    (["--can", "nosuchbus:0"], r"python-can has no interface 'nosuchbus'.*socketcan"),
    (["--can", "virtual:x", "--publish-message", "NOPE", "--publish-signals", "beta=Beta"],
     r"car\.dbc: no message 'NOPE' to publish the estimate in"),
    (["--can", "virtual:x", "--publish-message", "SIDESLIP"],
     r"--publish-message SIDESLIP needs --publish-signals .*SIDESLIP has Beta, BetaSigma, "
     r"BetaValid"),
    (["--can", "virtual:x", "--publish-message", "SIDESLIP", "--publish-signals", "beta=Bet"],
     r"message SIDESLIP has no signal 'Bet' \(for beta\); close names: Beta"),
    (["--can", "virtual:x", "--publish-message", "IMU_1", "--publish-signals", "beta=AccX"],
     r"signal IMU_1\.AccX \(for beta\) is in 'm/s\^2'; an angle is published in rad"),
    (["--can", "virtual:x", "--max-age", "steer=0.2"],
     r"age limit for steer: not a live channel"),
    (["--can", "virtual:x", "--out", "beta.parquet"], r"writes an MCAP file"),
])
def test_what_cannot_run_is_refused_in_one_line(bus, args, expected):
    res = CliRunner().invoke(main, ["live", "--observer", "kinematic", "--mapping",
                                    str(bus["mapping"]), *args])
    assert res.exit_code == 1, res.output  # a failed run: 2 is for usage errors
    assert re.search(expected, res.output), res.output
    assert len(res.output.strip().splitlines()) == 1, res.output


class _InterruptedBus:
    """Hands out frames, then raises KeyboardInterrupt as Ctrl-C would inside ``recv``."""

    def __init__(self, frames: list) -> None:
        self.frames = iter(frames)
        self.sent: list = []

    def recv(self, timeout: float | None = None):  # noqa: ANN201
        m = next(self.frames, None)
        if m is None:
            raise KeyboardInterrupt
        return m

    def send(self, msg) -> None:  # noqa: ANN001
        self.sent.append(msg)

    def shutdown(self) -> None:
        pass


def test_ctrl_c_stops_cleanly_and_closes_the_mcap(bus, tmp_path):
    from sideslip.commands.live import live

    out = tmp_path / "beta.mcap"
    run = live("virtual:none", mapping=bus["mapping"], observer_name="kinematic",
               out_path=out, bus=_InterruptedBus(bus["frames"][:600]))
    assert run.interrupted and run.n_frames == 600
    # 100 samples of frames; the open tick is closed at the stop
    assert run.n_steps == 100
    got = _columns(out)  # a finished file: the reader needs its summary
    assert len(got["ns"]) == 100


def test_the_receive_loop_stops_on_bus_time(bus):
    from sideslip.io.live import receive

    frames = list(receive(_InterruptedBus(bus["frames"]), duration_s=5.0))
    assert frames[-1].timestamp - T0_S < 5.0 <= frames[-1].timestamp - T0_S + PERIOD_S
    assert len(list(receive(_InterruptedBus(bus["frames"]), max_frames=7))) == 7


def _site_live_section() -> tuple[str, list[list[str]]]:
    from tests.docs_blocks import bash_commands, section

    title = "Live on the bus"
    return section("logs.md", title), bash_commands("logs.md", title)


def test_the_site_live_command_runs_as_written_on_a_virtual_bus(bus, monkeypatch):
    from sideslip.cli_live import live_command
    from sideslip.io.live import AGE_PERIODS, MIN_AGE_S

    body, cmds = _site_live_section()
    assert f"max({AGE_PERIODS:g} periods" in body and f"{MIN_AGE_S:g} s)" in body
    (cmd,) = [c for c in cmds if c[:2] == ["sideslip", "live"]]
    known = {o for p in live_command.params for o in p.opts}
    used = [a.split("=")[0] for a in cmd if a.startswith("--")]
    assert used and set(used) <= known, set(used) - known
    # as written, but on a virtual bus instead of the page's
    monkeypatch.chdir(bus["dir"])
    args = list(cmd[2:])
    for opt in ("--can", "--mapping"):  # _live gives a fresh virtual bus and the test mapping
        i = args.index(opt)
        del args[i:i + 2]
    res, _ = _live(bus, *args)
    assert res.exit_code == 0, res.output
    assert "1000 estimates" in res.output
