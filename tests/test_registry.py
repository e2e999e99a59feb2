"""The observer registry: one list, traits that agree with the classes, labels, errors."""

import subprocess
import sys

import pytest

from sideslip.errors import ConfigError
from sideslip.observers import (
    KinematicObserver,
    Monitored,
    make_observer,
    observer_class,
    observer_config,
    observer_label,
    observer_names,
    observer_traits,
    training_presets,
)


def test_names_in_the_order_of_the_paper_tables():
    assert observer_names() == ("kinematic", "ekf-dbm", "hybrid-gru", "hybrid-mlp",
                                "hybrid-mlp-stage1")
    assert observer_names(learned=True) == ("hybrid-gru", "hybrid-mlp", "hybrid-mlp-stage1")
    assert observer_names(learned=False) == ("kinematic", "ekf-dbm")
    assert observer_names(exportable=True) == observer_names(learned=True)


@pytest.mark.parametrize("name", observer_names())
def test_traits_agree_with_the_class(name):
    cls = observer_class(name)
    t = observer_traits(name)
    assert cls.name == t.name == name
    assert cls.needs_fit == t.needs_fit
    assert t.presets == tuple(getattr(cls, "presets", {}))
    assert observer_config(name, "quick") == ({"preset": "quick"} if t.presets else {})
    assert t.label and t.channels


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
    assert m.is_fitted and not m.needs_fit and m.describe() == {}
    assert Monitored.wrap(m) is m and Monitored.wrap(obs).observer is obs


def test_importing_the_observers_does_not_import_torch():
    code = ("import sys, sideslip.observers as o; o.observer_names(); o.observer_traits('hybrid-mlp'); "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
