"""A reference given as velocities: β_ref = atan2(vy_ref, vx_ref) where only the velocities are
given; where β_ref is given too, the two must agree (or the log is refused, naming where).

Logs are generated drives (tests/conftest.turning_recording, whose β is known by
construction, and the simulator) written as CSV in a foreign shape with a mapping file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from tests.conftest import turning_recording

import sideslip.io as sio
from sideslip.errors import UnitError
from sideslip.evaluation.protocol import run_protocol
from sideslip.observers import make_observer
from sideslip.signals import (
    Recording,
    check_reference,
    usable_reference,
    validate,
    with_reference_sideslip,
)

HEADER = """
[log]
vehicle = "stadtpilot-a6"
time = { column = "t", unit = "s" }

[channels.ay_mps2]
column = "ay"
unit = "m/s^2"

[channels.yaw_rate_radps]
column = "yaw"
unit = "rad/s"

[channels.steer_angle_rad]
column = "delta"
unit = "rad"

[channels.speed_mps]
column = "v"
unit = "km/h"
"""
VELOCITIES = """
[channels.vx_ref_mps]
column = "INS_vx"
unit = "km/h"

[channels.vy_ref_mps]
column = "INS_vy"
unit = "km/h"
"""
BETA = """
[channels.beta_ref_rad]
column = "INS_beta"
unit = "deg"
"""


def write_log(tmp_path: Path, rec: Recording, *, velocities: bool = True, beta: bool = True,
              beta_deg: np.ndarray | None = None) -> tuple[Path, Path]:
    """``rec`` as an INS-style CSV (km/h, degrees) and its mapping: (log, mapping)."""
    cols = {"t": rec.t_s, "ay": rec["ay_mps2"], "yaw": rec["yaw_rate_radps"],
            "delta": rec["steer_angle_rad"], "v": rec["wheel_speed_rl_mps"] * 3.6}
    text = HEADER
    if velocities:
        cols |= {"INS_vx": rec["vx_ref_mps"] * 3.6, "INS_vy": rec["vy_ref_mps"] * 3.6}
        text += VELOCITIES
    if beta:
        cols["INS_beta"] = np.degrees(rec["beta_ref_rad"]) if beta_deg is None else beta_deg
        text += BETA
    pd.DataFrame(cols).to_csv(tmp_path / "ins.csv", index=False)
    (tmp_path / "ins.toml").write_text(text)
    return tmp_path / "ins.csv", tmp_path / "ins.toml"


def load(folder: Path, rec: Recording, **kw: object) -> Recording:
    """``rec`` written by :func:`write_log` into ``folder`` and read back (one recording)."""
    folder.mkdir(parents=True, exist_ok=True)
    log, mapping = write_log(folder, rec, **kw)  # type: ignore[arg-type]
    (out,) = sio.load(log, mapping=mapping)
    return out


def test_beta_ref_is_derived_from_the_velocities(tmp_path: Path) -> None:
    truth = turning_recording(n=2000)
    rec = load(tmp_path, truth, beta=False)
    # the generator's β, by construction (vx = v·cosβ, vy = v·sinβ)
    np.testing.assert_allclose(rec["beta_ref_rad"], truth["beta_ref_rad"], atol=1e-9)
    assert any("beta_ref_rad = atan2(vy_ref_mps, vx_ref_mps), derived" in n
               for n in rec.meta.notes)


def test_a_velocities_only_log_scores_like_one_with_beta(tmp_path: Path) -> None:
    truth = turning_recording(n=3000)
    with_v = load(tmp_path / "a", truth, beta=False)
    with_b = load(tmp_path / "b", truth, velocities=False)
    obs = make_observer("kinematic", "stadtpilot-a6")
    a = run_protocol(obs, [with_v], part="all").scenarios["overall"]
    b = run_protocol(obs, [with_b], part="all").scenarios["overall"]
    assert a.n == b.n > 2500
    assert a.mae_deg == pytest.approx(b.mae_deg, abs=1e-6)


def test_consistent_velocities_and_beta_pass(tmp_path: Path) -> None:
    truth = turning_recording(n=2000)
    # a reference 0.3° off (noise of a second sensor) is within the tolerance
    noisy = np.degrees(truth["beta_ref_rad"]) + 0.3 * np.sin(np.arange(len(truth)))
    rec = load(tmp_path, truth, beta_deg=noisy)
    np.testing.assert_allclose(np.degrees(rec["beta_ref_rad"]), noisy, atol=1e-9)
    assert not any("derived" in n for n in rec.meta.notes)


def test_flipped_beta_sign_is_refused_with_span_and_cause(tmp_path: Path) -> None:
    truth = turning_recording(n=2000)
    log, mapping = write_log(tmp_path, truth, beta_deg=-np.degrees(truth["beta_ref_rad"]))
    largest = 2 * np.degrees(np.max(np.abs(truth["beta_ref_rad"])))  # β vs −β
    with pytest.raises(UnitError, match=r"beta_ref_rad and atan2\(vy_ref_mps, vx_ref_mps\) "
                       r"disagree by more than 1° in \d+ of 2000 moving samples, first at "
                       rf"t=\d.*largest {largest:.2f}°.*the sign of vy_ref_mps or of "
                       r"beta_ref_rad is flipped.*INS_beta"):
        sio.load(log, mapping=mapping)


def test_disagreement_in_one_span_is_named(tmp_path: Path) -> None:
    truth = turning_recording(n=2000)
    beta = np.degrees(truth["beta_ref_rad"])
    beta[1000:1100] += 2.0  # β of another sensor, 2° off for 2 s
    log, mapping = write_log(tmp_path, truth, beta_deg=beta)
    with pytest.raises(UnitError, match=r"in 100 of 2000 moving samples, first at "
                       r"t=20\.000-21\.980 s; largest 2\.00° at t=20\.00 s.*different "
                       r"sensors or points"):
        sio.load(log, mapping=mapping)


def test_short_glitches_and_standstill_are_not_judged() -> None:
    truth = turning_recording(n=2000)
    beta = truth["beta_ref_rad"].copy()
    beta[500:505] += 0.1  # 0.1 s glitch: below the 0.2 s that count
    check_reference(truth.with_channels(beta_ref_rad=beta))
    # a standstill: β from noisy velocities is any angle there, and not judged
    stop = slice(800, 1200)
    vx, vy = truth["vx_ref_mps"].copy(), truth["vy_ref_mps"].copy()
    rng = np.random.default_rng(0)
    vx[stop], vy[stop] = 0.01 * rng.standard_normal(400), 0.01 * rng.standard_normal(400)
    wheels = {}
    for w in truth.names:
        if w.startswith("wheel_speed"):
            wheels[w] = truth[w].copy()
            wheels[w][stop] = 0.0
    still = truth.with_channels(vx_ref_mps=vx, vy_ref_mps=vy, beta_ref_rad=None, **wheels)
    derived = with_reference_sideslip(still)
    assert np.max(np.abs(derived["beta_ref_rad"][stop])) > 1.0  # > plausible β, yet:
    validate(derived)
    assert not usable_reference(derived)[stop].any()


def test_simulated_velocities_give_the_simulated_beta(tmp_path: Path) -> None:
    from tests.test_validation_low_excitation import gentle_city_drive

    sim = gentle_city_drive()
    rec = load(tmp_path, sim.with_channels(
        wheel_speed_rl_mps=(sim["wheel_speed_rl_mps"] + sim["wheel_speed_rr_mps"]) / 2),
        beta=False)
    moving = usable_reference(sim)
    assert moving.sum() > 500
    # the simulator's reference: atan2 at 100 Hz, then resampled to 50 Hz
    err = np.abs(rec["beta_ref_rad"] - sim["beta_ref_rad"])[moving]
    assert np.degrees(err.max()) < 0.01


def test_evaluate_command_scores_a_velocities_only_log(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from sideslip.cli import main

    log, mapping = write_log(tmp_path, turning_recording(n=3000), beta=False)
    out = CliRunner().invoke(main, ["evaluate", "--observer", "kinematic", "--split", "all",
                                    str(log), "--mapping", str(mapping)])
    assert out.exit_code == 0, out.output
    assert "missing" not in out.output and "overall" in out.output
