"""A vehicle given as a TOML file: recordings carry its name and parameters, and a model is
checked against a recording by the parameters, not by the name or the file's path.

The logs are generated drives (tests/conftest.turning_recording) written as CSV in a foreign
shape (km/h, degrees, other names) with a mapping TOML whose ``[log] vehicle`` is a vehicle
TOML written by :meth:`VehicleParams.to_toml`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from tests.conftest import turning_recording

import sideslip.io as sio
from sideslip.errors import ArtifactError, VehicleError
from sideslip.observers import check_compatible, load_observer, make_observer
from sideslip.signals import Recording, RecordingMeta, recorded_vehicle
from sideslip.vehicle.presets import STADTPILOT_A6, VehicleParams

#: The user's car: the geometry of the drive generator (L = 2.712 m, lr = 1.578 m), own mass.
MY_CAR = STADTPILOT_A6.replace(name="my-car", source="weighed and measured by the owner",
                               mass_kg=1650.0, assumptions=())

MAPPING = """
[log]
vehicle = "{vehicle}"
time = {{ column = "Zeit", unit = "s" }}

[channels.ay_mps2]
column = "QuerBeschl"
unit = "m/s^2"

[channels.yaw_rate_radps]
column = "Gierrate"
unit = "deg/s"

[channels.steer_angle_rad]
column = "Lenkwinkel"
unit = "deg"

[channels.speed_mps]
column = "Geschw"
unit = "km/h"

[channels.beta_ref_rad]
column = "Schwimmwinkel"
unit = "deg"
"""


def write_drive(folder: Path, seed: int, vehicle_file: str) -> tuple[Path, Path]:
    """One generated drive as CSV + mapping naming ``vehicle_file``: (log, mapping)."""
    folder.mkdir(parents=True, exist_ok=True)
    rec = turning_recording(n=1500, seed=seed, name=f"drive{seed}")
    pd.DataFrame({
        "Zeit": rec.t_s,
        "QuerBeschl": rec["ay_mps2"],
        "Gierrate": np.degrees(rec["yaw_rate_radps"]),
        "Lenkwinkel": np.degrees(rec["steer_angle_rad"]),
        "Geschw": rec["wheel_speed_rl_mps"] * 3.6,
        "Schwimmwinkel": np.degrees(rec["beta_ref_rad"]),
    }).to_csv(folder / f"drive{seed}.csv", index=False)
    mapping = folder / "mapping.toml"
    mapping.write_text(MAPPING.format(vehicle=vehicle_file))
    return folder / f"drive{seed}.csv", mapping


def read_drive(folder: Path, seed: int, vehicle: VehicleParams, file_name: str = "car.toml"
               ) -> Recording:
    """The drive ``seed`` read with a vehicle TOML ``file_name`` holding ``vehicle``."""
    folder.mkdir(parents=True, exist_ok=True)
    vehicle.to_toml(folder / file_name)
    log, mapping = write_drive(folder, seed, file_name)
    (rec,) = sio.load(log, mapping=mapping)
    return rec


def trained_model(tmp_path: Path, vehicle_file: Path) -> Path:
    """A fitted observer for the car of ``vehicle_file``, saved as an artifact."""
    obs = make_observer("kinematic", str(vehicle_file))
    return obs.save(tmp_path / "model.safetensors")


def test_recording_names_the_vehicle_by_the_name_in_the_file(tmp_path: Path) -> None:
    rec = read_drive(tmp_path / "a", 0, MY_CAR)
    assert rec.meta.vehicle == "my-car"  # not the path 'car.toml'
    # the parameters travel with the recording, as the file holds them
    assert rec.meta.vehicle_parameters() == VehicleParams.from_toml(tmp_path / "a" / "car.toml")
    assert any("vehicle 'my-car' from" in n and "car.toml" in n for n in rec.meta.notes)


def test_model_of_one_drive_is_accepted_on_another_drive_of_the_car(tmp_path: Path) -> None:
    MY_CAR.to_toml(tmp_path / "car.toml")
    model = load_observer(trained_model(tmp_path, tmp_path / "car.toml"))
    # a second drive, in another folder, with a copy of the file under another file name
    # and another vehicle name: the same car
    renamed = MY_CAR.replace(name="my-car (2024 copy)", source="copied from the first drive")
    for rec in (read_drive(tmp_path / "drive1", 1, MY_CAR),
                read_drive(tmp_path / "drive2", 2, renamed, "the-car.toml")):
        check_compatible(model, rec)  # does not raise


def test_model_refuses_a_car_with_other_parameters_naming_them(tmp_path: Path) -> None:
    MY_CAR.to_toml(tmp_path / "car.toml")
    model = load_observer(trained_model(tmp_path, tmp_path / "car.toml"))
    heavier = MY_CAR.replace(mass_kg=1800.0, cornering_stiffness_rear_npr=1.6e5)
    rec = read_drive(tmp_path / "other", 1, heavier)
    assert rec.meta.vehicle == "my-car"  # same name, other car
    with pytest.raises(ArtifactError, match=r"drive1: recorded with vehicle 'my-car', whose "
                       r"parameters differ.*mass_kg 1650\.0 != 1800\.0; "
                       r"cornering_stiffness_rear_npr 150000\.0 != 160000\.0"):
        check_compatible(model, rec)
    check_compatible(model, rec, vehicle_strict=False)  # the user vouches for the model


def test_presets_compare_by_parameters_too(tmp_path: Path) -> None:
    preset_rec = turning_recording(n=500, vehicle="stadtpilot-a6")
    # a model built from a TOML file of the preset's values, under another name, fits
    STADTPILOT_A6.replace(name="our-a6").to_toml(tmp_path / "a6.toml")
    check_compatible(make_observer("kinematic", str(tmp_path / "a6.toml")), preset_rec)
    # the preset's model does not fit the user's car
    mine = read_drive(tmp_path / "mine", 0, MY_CAR)
    with pytest.raises(ArtifactError, match=r"mass_kg 1578\.0 != 1650\.0"):
        check_compatible(make_observer("kinematic", "stadtpilot-a6"), mine)


def test_vehicle_of_unknown_parameters_is_compared_by_name() -> None:
    rec = turning_recording(n=500, vehicle="someone-elses-car")
    assert rec.meta.vehicle_parameters() is None
    with pytest.raises(ArtifactError, match=r"'someone-elses-car' \(no preset of that name"
                       r".*--vehicle FILE\.toml"):
        check_compatible(make_observer("kinematic", MY_CAR), rec)


def test_a_relative_vehicle_file_is_the_one_beside_the_mapping(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    # another car.toml in the working folder must not be taken instead
    (tmp_path / "cwd").mkdir()
    MY_CAR.replace(name="not-mine", mass_kg=2000.0).to_toml(tmp_path / "cwd" / "car.toml")
    monkeypatch.chdir(tmp_path / "cwd")
    rec = read_drive(tmp_path / "drive", 0, MY_CAR)
    assert rec.meta.vehicle_params == MY_CAR


def test_vehicle_override_on_reading_takes_name_and_parameters(tmp_path: Path) -> None:
    MY_CAR.to_toml(tmp_path / "car.toml")
    log, mapping = write_drive(tmp_path, 0, "stadtpilot-a6")
    (rec,) = sio.load(log, mapping=mapping, vehicle=str(tmp_path / "car.toml"))
    assert rec.meta.vehicle == "my-car" and rec.meta.vehicle_params == MY_CAR
    (preset,) = sio.load(log, mapping=mapping)
    assert preset.meta.vehicle == "stadtpilot-a6" and preset.meta.vehicle_params is None
    assert preset.meta.vehicle_parameters() is STADTPILOT_A6


def test_vehicle_parameters_survive_the_canonical_file(tmp_path: Path) -> None:
    rec = read_drive(tmp_path / "a", 0, MY_CAR)
    again = sio.read_canonical(sio.write_canonical(rec, tmp_path / "drive.parquet"))
    assert again.equals(rec)
    assert again.meta.vehicle_params == MY_CAR
    assert RecordingMeta.from_dict(rec.meta.to_dict()) == rec.meta


def test_recorded_vehicle_of_several_drives(tmp_path: Path) -> None:
    a = read_drive(tmp_path / "a", 0, MY_CAR)
    b = read_drive(tmp_path / "b", 1, MY_CAR.replace(name="renamed"))
    assert recorded_vehicle([a, b]) == MY_CAR
    c = read_drive(tmp_path / "c", 2, MY_CAR.replace(lf_m=1.2, lr_m=1.512))
    with pytest.raises(VehicleError, match=r"different parameters.*drive0 \('my-car'\) and "
                       r"drive2 \('my-car'\) differ in lf_m 1\.134 != 1\.2; lr_m 1\.578 != 1\.512"):
        recorded_vehicle([a, c])
    assert recorded_vehicle([turning_recording(n=200, vehicle="")]) is None
    with pytest.raises(VehicleError, match=r"'nobody'.*no preset"):
        recorded_vehicle([turning_recording(n=200, vehicle="nobody")])


def test_same_parameters_ignores_name_source_and_assumptions() -> None:
    twin = MY_CAR.replace(name="twin", source="another citation", assumptions=("mu_nominal",))
    assert MY_CAR.same_parameters(twin) and MY_CAR != twin
    assert MY_CAR.parameter_differences(MY_CAR.replace(driven_axle="rear")) == [
        "driven_axle 'front' != 'rear'"]


def test_the_reader_applies_the_vehicle_files_steering_offset_once(tmp_path):
    """The one home of the steering zero offset: read/load given the vehicle file (or a mapping
    naming it) subtract steer_offset_rad from the logged angle, once, and say so in the
    metadata; calibrate=False gives the angle as logged; an exported model's checks accept the
    result (the angle the observers were trained on)."""
    from sideslip.commands import read_logs
    from sideslip.signals.calibration import apply_steer_offset, steer_offset_applied_rad

    offset = 0.0135  # rad at the road wheel, as `sideslip identify` writes it
    car = MY_CAR.replace(steer_offset_rad=offset)
    car.to_toml(tmp_path / "car.toml")
    MY_CAR.to_toml(tmp_path / "plain.toml")
    log, mapping = write_drive(tmp_path / "a", 3, str(tmp_path / "plain.toml"))
    (raw,) = sio.read(log, mapping=mapping, vehicle=str(tmp_path / "car.toml"), calibrate=False)
    (cal,) = sio.read(log, mapping=mapping, vehicle=str(tmp_path / "car.toml"))
    np.testing.assert_array_equal(raw["steer_angle_rad"] - offset, cal["steer_angle_rad"])
    assert steer_offset_applied_rad(raw) == 0.0 and steer_offset_applied_rad(cal) == offset
    assert any("steering zero offset" in n for n in cal.meta.notes)
    # applied once: again by hand or by the commands' reader, nothing changes
    assert apply_steer_offset(cal, car) is cal
    (cmd,) = read_logs(log, str(mapping), str(tmp_path / "car.toml"), rate_hz=None)
    np.testing.assert_array_equal(cmd["steer_angle_rad"], cal["steer_angle_rad"])
    # the mapping naming the vehicle file is a vehicle given; a vehicle without an offset
    # leaves the angle as logged
    log2, mapping2 = write_drive(tmp_path / "b", 3, str(tmp_path / "car.toml"))
    (by_map,) = sio.read(log2, mapping=mapping2)
    np.testing.assert_array_equal(by_map["steer_angle_rad"], cal["steer_angle_rad"])
    (plain,) = sio.read(log, mapping=mapping)
    np.testing.assert_array_equal(plain["steer_angle_rad"], raw["steer_angle_rad"])
    # load: resampled first, then calibrated (the commands' numbers)
    (loaded,) = sio.load(log, mapping=mapping, vehicle=str(tmp_path / "car.toml"))
    (loaded_raw,) = sio.load(log, mapping=mapping, vehicle=str(tmp_path / "car.toml"),
                             calibrate=False)
    np.testing.assert_array_equal(loaded_raw["steer_angle_rad"] - offset,
                                  loaded["steer_angle_rad"])
