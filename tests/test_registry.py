"""The observer registry: one list, traits that agree with the classes, labels, errors."""

import subprocess
import sys

import pytest

from sideslip.errors import ConfigError
from sideslip.observers import (
    KinematicObserver,
    Monitored,
    make_observer,
    missing_channels,
    observer_class,
    observer_config,
    observer_label,
    observer_names,
    observer_traits,
    training_presets,
)
from sideslip.signals.redundancy import UNFITTED


def test_names_in_the_order_of_the_paper_tables():
    assert observer_names() == ("kinematic", "ekf-dbm", "hybrid-gru", "hybrid-mlp",
                                "hybrid-mlp-stage1", "hybrid-tcn")
    assert observer_names(learned=True) == ("hybrid-gru", "hybrid-mlp", "hybrid-mlp-stage1",
                                            "hybrid-tcn")
    assert observer_names(learned=False) == ("kinematic", "ekf-dbm")
    assert observer_names(exportable=True) == ("hybrid-gru", "hybrid-mlp", "hybrid-mlp-stage1",
                                               "hybrid-tcn")


@pytest.mark.parametrize("name", observer_names())
def test_traits_agree_with_the_class(name):
    cls = observer_class(name)
    t = observer_traits(name)
    assert cls.name == t.name == name
    assert cls.needs_fit == t.needs_fit
    assert t.presets == tuple(getattr(cls, "presets", {}))
    assert observer_config(name, "quick") == ({"preset": "quick"} if t.presets else {})
    assert t.label


def test_labels_and_presets():
    assert observer_label("hybrid-mlp") == "Hybrid MLP (ours)"
    assert observer_label("not-registered") == "not-registered"
    assert training_presets() == ("paper", "quick")


def test_unknown_observer_is_a_config_error_naming_the_known_ones():
    with pytest.raises(ConfigError, match="unknown observer 'nope'.*kinematic"):
        observer_traits("nope")
    with pytest.raises(ConfigError, match="unknown observer"):
        make_observer("nope", "stadtpilot-a6")


def test_make_observer_and_the_monitoring_wrapper_forward_what_callers_need():
    obs = make_observer("kinematic", "stadtpilot-a6")
    assert isinstance(obs, KinematicObserver)
    m = Monitored(obs)
    assert m.observer is obs and m.name == "kinematic" and m.vehicle is obs.vehicle
    assert m.input_channels() == ("steer_angle_rad",) and m.monitor_bits == obs.monitor_bits
    assert m.is_fitted and not m.needs_fit
    v = obs.vehicle
    assert m.describe() == {"sigma": {**obs.sigma_model.to_dict(),
                                      "note": "not calibrated (nothing fitted)"},
                            "monitor": UNFITTED.to_dict(),
                            # what β_kin uses (the report's observer settings show it)
                            "formula": "β_kin = atan(l_r·tan δ / (l_f + l_r)) (paper eq. 1)",
                            "uses": obs.describe()["uses"],
                            "params": {"lf_m": v.lf_m, "lr_m": v.lr_m}, "fit": {"tuned": False}}
    assert "steer_angle_rad" in m.describe()["uses"]
    assert Monitored.wrap(m) is m and Monitored.wrap(obs).observer is obs


def test_importing_the_observers_does_not_import_torch():
    code = ("import sys, sideslip.observers as o; o.observer_names(); o.observer_traits('hybrid-mlp'); "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


WHEELS = ("wheel_speed_fl_mps", "wheel_speed_fr_mps", "wheel_speed_rl_mps", "wheel_speed_rr_mps")
CAN_LOG = ("ay_mps2", "yaw_rate_radps", "speed_mps", "steer_angle_rad")  # no ax, no reference


def test_missing_channels_names_what_each_observer_lacks():
    full = ("ax_mps2", *CAN_LOG[:2], *WHEELS, "steer_angle_rad", "beta_ref_rad")
    assert all(missing_channels(n, full) == () for n in observer_names())
    # a CAN export without ax and without a reference: physics runs, learned cannot train
    assert missing_channels("kinematic", CAN_LOG) == ()
    assert missing_channels("ekf-dbm", CAN_LOG) == ()
    for name in observer_names(learned=True):
        assert missing_channels(name, CAN_LOG) == ("beta_ref_rad (a reference, to train on)",)
        assert missing_channels(name, (*CAN_LOG, "beta_ref_rad")) == ()
    # no yaw rate: the EKF names it; three wheel speeds are no speed
    lacks = missing_channels("ekf-dbm", ("ay_mps2", "steer_angle_rad", *WHEELS[:3]))
    assert lacks[0] == "yaw_rate_radps"
    assert lacks[1].startswith("speed_mps or wheel_speed_fl_mps+") and len(lacks) == 2
    assert missing_channels("kinematic", ("ay_mps2",)) == ("steer_angle_rad",)


@pytest.mark.parametrize("name", observer_names())
def test_declared_needs_are_what_the_observer_needs_to_run(name):
    """A log with exactly the declared needs (either speed alternative) runs the observer;
    without one of them it fails, naming the channel."""
    from tests.conftest import turning_recording

    from sideslip.errors import SideslipError

    cls = observer_class(name)
    rec = turning_recording(n=1500, v_mps=12)
    rec = rec.with_channels(rec.meta, speed_mps=rec["wheel_speed_fl_mps"])
    for alt in (0, 1):
        keep = {c for need in cls.required_channels for c in need[min(alt, len(need) - 1)]}
        if cls.needs_fit:
            keep.add("beta_ref_rad")
        log = rec.without(*(c for c in rec.names if c not in keep))
        assert missing_channels(name, log.names) == ()
        obs = make_observer(name, "stadtpilot-a6", **observer_config(name, "quick"))
        if cls.needs_fit:
            obs.fit([log])
        assert Monitored(obs).estimate(log).beta_rad.shape == (len(log),)
        for need in cls.required_channels:
            channels = {c for a in need for c in a}
            short = log.without(*(c for c in log.names if c in channels))
            assert missing_channels(name, short.names)
            with pytest.raises(SideslipError, match="|".join(sorted(channels & set(log.names)))):
                fresh = make_observer(name, "stadtpilot-a6", **observer_config(name, "quick"))
                if cls.needs_fit:
                    fresh.fit([short])
                Monitored(fresh).estimate(short)
