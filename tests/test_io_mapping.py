"""Mapping files: parsing, the conversion equation, and loud validation of everything unknown."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sideslip.errors import MappingError, SideslipError, UnitError
from sideslip.io.mapping import ColumnMapping, ColumnSpec, TimeSpec, load_mapping, parse_mapping
from sideslip.units import G_MPS2
from sideslip.vehicle.presets import ME227_2021, STADTPILOT_A6

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "mapping-example.toml"

BASE = """
[log]
vehicle = "stadtpilot-a6"
time = { column = "Time", unit = "s" }

[channels.ay_mps2]
column = "LatAcc"
unit = "g"
"""


def test_example_mapping_file_is_valid() -> None:
    m = load_mapping(EXAMPLE)
    assert m.vehicle == "stadtpilot-a6"
    assert m.time == TimeSpec("Time", "s")
    assert set(m.channels) == {"ax_mps2", "ay_mps2", "yaw_rate_radps", "steer_angle_rad",
                               "speed_mps"}
    assert m.channels["steer_angle_rad"].steering_wheel
    assert m.steering_ratio == STADTPILOT_A6.steering_ratio
    assert m.channels["speed_mps"].source == "ESC vehicle speed"
    assert m.origin == str(EXAMPLE)


def test_site_mapping_example_parses(tmp_path, monkeypatch) -> None:
    """The mapping shown in the site's 'Bring your own log' (docs/logs.md) is valid, and so is
    its vehicle-file snippet (docs stay honest)."""
    from tests.docs_blocks import blocks

    shown = blocks("logs.md", "Bring your own log")
    block = next(text for lang, text in shown if lang == "toml")
    vehicle_line = next(ln for ln in block.splitlines() if ln.strip().startswith("vehicle"))
    m = parse_mapping(block.replace(vehicle_line, 'vehicle = "stadtpilot-a6"'))
    assert "ay_mps2" in m.channels and m.time is not None
    # the vehicle file written by the page's Python block is the preset with its changes
    (code,) = [text for lang, text in shown if lang == "python"]
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "logs.md", "exec"), {})
    from sideslip.vehicle import get_vehicle

    car = get_vehicle(str(tmp_path / "my-car.toml"))
    assert car.name == "my-car" and car.mass_kg == 1720.0
    assert car.replace(name="stadtpilot-a6", mass_kg=get_vehicle("stadtpilot-a6").mass_kg
                       ) == get_vehicle("stadtpilot-a6")


def test_conversion_equation_hand_computed() -> None:
    """SI = sign · f_unit · (raw · scale + offset), then / steering ratio."""
    spec = ColumnSpec("SW", "deg", sign=-1, scale=0.5, offset=2.0, steering_wheel=True)
    raw = np.array([0.0, 10.0, -30.0])
    expected = -(raw * 0.5 + 2.0) * math.pi / 180.0 / 15.8
    np.testing.assert_allclose(spec.apply(raw, "steer_angle_rad", 15.8), expected, rtol=1e-15)
    ay = ColumnSpec("LatAcc", "g").apply(np.array([0.5]), "ay_mps2")
    assert ay[0] == pytest.approx(0.5 * G_MPS2, rel=1e-15)
    v = ColumnSpec("VehSpd", "km/h").apply(np.array([36.0]), "speed_mps")
    assert v[0] == pytest.approx(10.0, rel=1e-15)
    t = TimeSpec("Time", "ms", offset=-1000.0).apply(np.array([1000.0, 1010.0]))
    np.testing.assert_allclose(t, [0.0, 0.01], atol=1e-15)


def test_code_mapping_equals_file_mapping() -> None:
    text = BASE + '\n[channels.steer_angle_rad]\ncolumn = "SW"\nunit = "deg"\nsteering_wheel = true\n'
    from_file = parse_mapping(text)
    in_code = ColumnMapping(
        channels={"ay_mps2": ColumnSpec("LatAcc", "g"),
                  "steer_angle_rad": ColumnSpec("SW", "deg", steering_wheel=True)},
        time=TimeSpec("Time", "s"), vehicle="stadtpilot-a6")
    assert from_file == in_code


def test_unknown_channel_suggests_close_names() -> None:
    text = BASE.replace("[channels.ay_mps2]", "[channels.ay_mps]")
    with pytest.raises(MappingError, match=r"'ay_mps' is not a channel.*did you mean 'ay_mps2'"):
        parse_mapping(text)
    with pytest.raises(MappingError, match=r"did you mean 'yaw_rate_radps'"):
        parse_mapping(BASE + '[channels.yaw_rate_rad]\ncolumn = "r"\nunit = "rad/s"\n')


def test_time_as_channel_is_redirected() -> None:
    with pytest.raises(MappingError, match=r"\[log\]\.time"):
        parse_mapping(BASE + '[channels.t_s]\ncolumn = "Time"\nunit = "s"\n')


def test_unknown_unit() -> None:
    with pytest.raises(UnitError, match=r"channel ay_mps2: unknown unit 'gee'"):
        parse_mapping(BASE.replace('unit = "g"', 'unit = "gee"'))


@pytest.mark.parametrize("channel,unit,kind", [
    ("speed_mps", "deg", "rad"),
    ("steer_angle_rad", "km/h", "m/s"),
    ("yaw_rate_radps", "deg", "rad"),   # an angle is not a rate
    ("ay_mps2", "m/s", "m/s"),
])
def test_unit_that_does_not_fit_the_channel(channel: str, unit: str, kind: str) -> None:
    text = BASE.replace("[channels.ay_mps2]", f"[channels.{channel}]").replace(
        'unit = "g"', f'unit = "{unit}"')
    with pytest.raises(UnitError, match=rf"channel {channel}: unit '{unit}' is a '{kind}' unit"):
        parse_mapping(text)


def test_time_unit_must_be_a_time() -> None:
    with pytest.raises(UnitError, match=r"channel time: unit 'm/s'"):
        parse_mapping(BASE.replace('unit = "s" }', 'unit = "m/s" }'))


@pytest.mark.parametrize("where,old,new,hint", [
    ("[channels.ay_mps2]", 'column = "LatAcc"', 'colum = "LatAcc"\ncolumn = "x"', "'column'"),
    ("[log]", 'vehicle = "stadtpilot-a6"', 'vehicle = "stadtpilot-a6"\nvehicel = "x"', "'vehicle'"),
    ("[log].time", '"s" }', '"s", ofset = 1 }', "'offset'"),
])
def test_unknown_key_suggests(where: str, old: str, new: str, hint: str) -> None:
    with pytest.raises(MappingError, match=rf"unknown key .* in {re_escape(where)}; did you mean "
                                           rf"{hint}"):
        parse_mapping(BASE.replace(old, new))


def re_escape(s: str) -> str:
    import re

    return re.escape(s)


def test_unknown_top_level_table() -> None:
    with pytest.raises(MappingError, match=r"unknown key 'channel' in the top level.*'channels'"):
        parse_mapping(BASE + '[channel.ax_mps2]\ncolumn = "a"\nunit = "m/s^2"\n')


@pytest.mark.parametrize("line,match", [
    ("sign = 2", r"sign must be \+1 or -1"),
    ("scale = 0", r"scale must not be 0"),
    ('scale = "big"', r"scale must be a finite number"),
    ("offset = nan", r"offset must be a finite number"),
    ("steering_wheel = true", r"steering_wheel = true is only for steer_angle_rad"),
    ("steering_wheel = 1", r"steering_wheel must be true or false"),
    ("source = 3", r"source must be a string"),
])
def test_bad_values(line: str, match: str) -> None:
    with pytest.raises(MappingError, match=match):
        parse_mapping(BASE + line + "\n")


def test_missing_column_or_unit_key() -> None:
    with pytest.raises(MappingError, match=r"needs 'unit'.*'m/s\^2'"):
        parse_mapping(BASE.replace('unit = "g"\n', ""))
    with pytest.raises(MappingError, match=r"needs 'column'"):
        parse_mapping(BASE.replace('column = "LatAcc"\n', ""))


def test_steering_wheel_needs_a_ratio() -> None:
    text = BASE.replace('vehicle = "stadtpilot-a6"\n', "") + (
        '[channels.steer_angle_rad]\ncolumn = "SW"\nunit = "deg"\nsteering_wheel = true\n')
    with pytest.raises(MappingError, match=r"steering_wheel = true needs the steering ratio"):
        parse_mapping(text)
    m = parse_mapping(text + "steering_ratio = 14.0\n")
    assert m.steering_ratio == 14.0
    with pytest.raises(MappingError, match=r"steering_ratio 0\.5 is implausible"):
        parse_mapping(text + "steering_ratio = 0.5\n")


def test_unknown_vehicle() -> None:
    with pytest.raises(MappingError, match=r"\[log\]\.vehicle: unknown vehicle 'audi-a6'"):
        parse_mapping(BASE.replace("stadtpilot-a6", "audi-a6"))


def test_vehicle_toml_next_to_mapping(tmp_path: Path) -> None:
    ME227_2021.replace(name="my-car", steering_ratio=14.5).to_toml(tmp_path / "car.toml")
    (tmp_path / "map.toml").write_text(
        BASE.replace("stadtpilot-a6", "car.toml")
        + '[channels.steer_angle_rad]\ncolumn = "SW"\nunit = "deg"\nsteering_wheel = true\n')
    m = load_mapping(tmp_path / "map.toml")
    assert Path(m.vehicle) == (tmp_path / "car.toml").resolve()
    assert m.steering_ratio == 14.5


def test_speed_mps_with_four_wheel_speeds_is_rejected() -> None:
    wheels = "".join(f'[channels.wheel_speed_{w}_mps]\ncolumn = "{w}"\nunit = "m/s"\n'
                     for w in ("fl", "fr", "rl", "rr"))
    parse_mapping(BASE + wheels)  # fine
    with pytest.raises(MappingError, match="speed_mps only where the log has no wheel speeds"):
        parse_mapping(BASE + wheels + '[channels.speed_mps]\ncolumn = "v"\nunit = "m/s"\n')


def test_no_channels() -> None:
    with pytest.raises(MappingError, match=r"no \[channels\.\*\] table"):
        parse_mapping('[log]\ntime = "Time"\n')


def test_invalid_toml_and_unreadable_file(tmp_path: Path) -> None:
    with pytest.raises(MappingError, match="not valid TOML"):
        parse_mapping("[log\nvehicle = ")
    with pytest.raises(MappingError, match="cannot read mapping file"):
        load_mapping(tmp_path / "absent.toml")
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(MappingError, match="UTF-8"):
        load_mapping(p)


def test_garbage_mapping_raises_only_package_errors() -> None:
    """Random TOML-ish text never escapes as anything but a SideslipError."""
    rng = np.random.default_rng(0)
    pieces = ["[log]", "[channels.ay_mps2]", 'column = "x"', 'unit = "g"', "sign = -1",
              "time = 3", 'time = { column = 1 }', "rate_hz = -1", "[channels]", "x = [1, 2]",
              'unit = 5', "scale = 1e400", "steering_wheel = true", "[[channels.ax_mps2]]",
              'vehicle = ""', "group = -2", "= =", "channels = 1"]
    for _ in range(300):
        text = "\n".join(rng.choice(pieces, size=int(rng.integers(1, 8))))
        try:
            parse_mapping(text)
        except SideslipError:
            pass
