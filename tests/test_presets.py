import pytest
from tests.conftest import shared_path

from sideslip.errors import VehicleError
from sideslip.vehicle import PRESETS, VehicleParams, get_vehicle


def test_paper_table_one():
    a6 = get_vehicle("stadtpilot-a6")
    assert (a6.mass_kg, a6.lf_m, a6.lr_m, a6.track_front_m, a6.yaw_inertia_kgm2) == (
        1578.0, 1.134, 1.578, 1.513, 2924.0)
    # what Table I lacks is marked as an assumption
    assert {"cog_height_m", "wheel_radius_m", "steering_ratio"} <= set(a6.assumptions)


def test_race_car_preset():
    v = get_vehicle("revs-250lm")
    assert v.yaw_inertia_kgm2 == pytest.approx(1605, rel=2e-3)
    assert (v.cornering_stiffness_front_npr, v.cornering_stiffness_rear_npr) == (7.0e4, 1.2e5)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_toml_round_trip(tmp_path, name):
    p = tmp_path / "car.toml"
    PRESETS[name].to_toml(p)
    assert VehicleParams.from_toml(p) == PRESETS[name]
    assert get_vehicle(str(p)) == PRESETS[name]


def test_understeer_gradient_formula():
    v = get_vehicle("stadtpilot-a6")
    K = v.mass_kg / v.wheelbase_m * (v.lr_m / v.cornering_stiffness_front_npr
                                     - v.lf_m / v.cornering_stiffness_rear_npr)
    assert v.understeer_gradient_rad_per_mps2 == pytest.approx(K)
    assert K > 0  # the preset understeers


def test_bad_vehicle_files(tmp_path):
    p = tmp_path / "car.toml"
    p.write_text('[vehicle]\nname = "x"\nmass_kg = 1500\n')
    with pytest.raises(VehicleError, match="missing vehicle field"):
        VehicleParams.from_toml(p)
    with pytest.raises(VehicleError, match="lf_m must be a positive"):
        get_vehicle("stadtpilot-a6").replace(lf_m=-1.0)
    with pytest.raises(VehicleError, match="wheelbase"):
        get_vehicle("stadtpilot-a6").replace(lf_m=1134.0)
    with pytest.raises(VehicleError, match="unknown vehicle 'nope'"):
        get_vehicle("nope")


def test_me227_preset_matches_log():
    from sideslip.io.me227 import vehicle_params_from_mat

    pv = vehicle_params_from_mat(shared_path("me227-2021", "group1controller_2021-05-15_aa.mat"))
    v = get_vehicle("me227-2021")
    assert (v.mass_kg, v.lf_m, v.lr_m, v.yaw_inertia_kgm2) == (pv["m"], pv["a"], pv["b"],
                                                               pv["Izz"])
    assert (v.cornering_stiffness_front_npr, v.cornering_stiffness_rear_npr) == (pv["Cf"],
                                                                                 pv["Cr"])
    assert (v.track_front_m, v.track_rear_m, v.cog_height_m) == (pv["trackFront"],
                                                                 pv["trackRear"], pv["hcg"])
