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


@pytest.mark.parametrize("name", observer_names())
def test_the_traits_of_training_agree_with_the_class(name):
    """streamable, warm start and the grid are the registry's facts; the classes agree."""
    from sideslip.observers.learned.common import LearnedObserver
    from sideslip.observers.learned.streamable import StreamableObserver

    cls = observer_class(name)
    t = observer_traits(name)
    assert t.help and "\n" not in t.help
    assert t.streamable == issubclass(cls, StreamableObserver)
    assert t.warm_start == (issubclass(cls, LearnedObserver) and cls.can_warm_start())
    assert bool(t.grid) == t.learned
    if t.streamable:
        assert name in observer_names(streamable=True)


def test_the_learned_base_has_abstract_hooks_not_stubs():
    """Every hook a learned observer must fill is abstract: a subclass lacking one cannot be
    built, and the bases raise no NotImplementedError."""
    import inspect

    from sideslip.observers.learned import common, streamable, warm_start

    assert {"_fit_network", "_new_model", "_refresh_inference", "_network_spec",
            "_estimate", "_step", "_reset"} <= common.LearnedObserver.__abstractmethods__
    assert {"_features", "_train_network", "_training_data", "fit_streamed"} <= (
        streamable.StreamableObserver.__abstractmethods__)
    for module in (common, streamable, warm_start):
        assert "NotImplementedError" not in inspect.getsource(module), module.__name__

    class Partial(streamable.StreamableObserver):  # no hook filled
        name = "partial"

    with pytest.raises(TypeError, match="abstract"):
        Partial(make_observer("kinematic", "stadtpilot-a6").vehicle)


def _named_observers(path):
    """(line, what) of every registered observer name in the Python source ``path``: in a
    string that is not a docstring (any name, as a word: ``"hybrid-mlp"``, ``f"…kinematic…"``),
    as an identifier (``hybrid_mlp``), or anywhere in the text for names that are no English
    word (``hybrid-gru`` in a docstring or comment)."""
    import ast
    import re

    text = path.read_text()
    tree = ast.parse(text)
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, ast.Module | ast.ClassDef | ast.FunctionDef
                                | ast.AsyncFunctionDef)
                  and n.body and isinstance(n.body[0], ast.Expr)
                  and isinstance(n.body[0].value, ast.Constant)}
    names = observer_names()
    word = {n: re.compile(rf"(?<![\w.\-/:]){re.escape(n)}(?![\w\-])") for n in names}
    found = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                and id(node) not in docstrings):
            found += [(node.lineno, f"string naming {n}") for n in names
                      if word[n].search(node.value)]
        elif isinstance(node, ast.Name | ast.Attribute | ast.arg | ast.FunctionDef
                        | ast.ClassDef):
            ident = getattr(node, "id", None) or getattr(node, "attr", None) or getattr(
                node, "arg", None) or getattr(node, "name", "")
            found += [(node.lineno, f"identifier {ident}") for n in names if "-" in n
                      and n.replace("-", "_") in ident.lower()]
    for n in names:
        if "-" in n:
            found += [(text.count("\n", 0, m.start()) + 1, f"text naming {n}")
                      for m in word[n].finditer(text)]
    return found


def test_training_and_kernels_name_no_observer():
    """training/ and kernels/ train and compute whatever satisfies their protocols: no
    registered observer's name in their code (strings, identifiers) nor in their text."""
    from pathlib import Path

    import sideslip

    root = Path(sideslip.__file__).parent
    hits = [f"{p.relative_to(root)}:{line}: {what}"
            for folder in ("training", "kernels") for p in sorted((root / folder).glob("*.py"))
            for line, what in _named_observers(p)]
    assert not hits, hits


def test_the_name_finder_finds_names(tmp_path):
    """The finder of the test above is not blind: code and text naming observers."""
    p = tmp_path / "m.py"
    p.write_text('"""Trains the hybrid-gru."""\n\nDESC = "hybrid-mlp"\nhybrid_tcn_x = 1\n'
                 'x = f"the {DESC} and kinematic"\nMOD = "sideslip.observers.kinematic"\n')
    whats = [w for _, w in _named_observers(p)]
    assert "text naming hybrid-gru" in whats and "string naming hybrid-mlp" in whats
    assert "identifier hybrid_tcn_x" in whats and "string naming kinematic" in whats
    assert len([w for w in whats if "kinematic" in w]) == 1  # a module path is no name


#: The configuration keys saved artifacts have always stored (besides preset, inputs and the
#: training fields): the typed configurations must keep them, or old artifacts stop loading.
_ARTIFACT_KEYS = {
    "hybrid-mlp": {"stage1", "stage2", "kin_stage", "standardize_target", "min_speed_mps",
                   "envelope_margin_sigma", "physics_core", "correction_gain", "ekf"},
    "hybrid-gru": {"hidden", "projection", "head", "chunk_len", "burn_in", "small_angle",
                   "rate_min_speed_mps", "standardize_target", "min_speed_mps",
                   "envelope_margin_sigma", "warmup_steps", "physics_core", "correction_gain",
                   "ekf"},
    "hybrid-tcn": {"channels", "kernel", "dilations", "head", "window_len", "symmetric",
                   "ekf_features", "ekf", "min_speed_mps", "envelope_margin_sigma",
                   "standardize_target", "init", "init_statistics", "finetune",
                   "correction_gain", "even_offset", "finetune_objective", "self_supervision",
                   "capacity"},
}
_ARTIFACT_KEYS["hybrid-mlp-stage1"] = _ARTIFACT_KEYS["hybrid-mlp"]


@pytest.mark.parametrize("name", observer_names(learned=True))
def test_a_learned_observer_is_configured_by_one_frozen_dataclass(name):
    """Defaults declared once (the dataclass), validated at construction, normalised, frozen;
    get_config writes the keys artifacts have always stored."""
    import dataclasses

    from sideslip.observers.learned.configs import LearnedConfig
    from sideslip.training.config import TRAIN_FIELDS

    cls = observer_class(name)
    assert issubclass(cls.config_type, LearnedConfig)
    assert cls.model_defaults == cls.config_type.defaults()
    assert set(cls.model_defaults) == _ARTIFACT_KEYS[name]
    obs = make_observer(name, "stadtpilot-a6", preset="quick")
    assert isinstance(obs.config, cls.config_type) and not hasattr(obs, "options")
    with pytest.raises(dataclasses.FrozenInstanceError):
        obs.config.min_speed_mps = 1.0  # type: ignore[misc]
    cfg = obs.get_config()
    assert set(cfg) == _ARTIFACT_KEYS[name] | TRAIN_FIELDS | {"preset"}
    again = make_observer(name, "stadtpilot-a6", **cfg)  # what from_artifact does
    assert again.config == obs.config and again.get_config() == cfg


@pytest.mark.parametrize(("name", "bad", "match"), [
    ("hybrid-mlp", {"kin_stage": 3}, "hybrid-mlp: kin_stage must be 1 or 2, got 3"),
    ("hybrid-gru", {"chunk_len": 10, "burn_in": 10}, "hybrid-gru: chunk_len must be ≥ 2"),
    ("hybrid-tcn", {"capacity": "huge"}, "hybrid-tcn: capacity must be None"),
    ("hybrid-tcn", {"init_statistics": "both"}, "hybrid-tcn: init_statistics must be"),
    ("hybrid-tcn", {"finetune_objective": "x"}, "hybrid-tcn: finetune_objective must be"),
    # the scalar fields' types, checked where the configuration is built
    ("hybrid-gru", {"hidden": 64.5}, "hybrid-gru: hidden must be a whole number, got 64.5"),
    ("hybrid-gru", {"hidden": "64"}, "hybrid-gru: hidden must be a whole number"),
    ("hybrid-tcn", {"symmetric": 1}, "hybrid-tcn: symmetric must be true or false, got 1"),
    ("hybrid-mlp", {"min_speed_mps": "3"}, "hybrid-mlp: min_speed_mps must be a number"),
])
def test_a_learned_configuration_is_validated_naming_the_observer(name, bad, match):
    with pytest.raises(ConfigError, match=match):
        make_observer(name, "stadtpilot-a6", **bad)


def test_layer_sizes_are_normalised_to_tuples_of_int():
    obs = make_observer("hybrid-mlp", "stadtpilot-a6", stage1=[8.0, 4], stage2=[2])
    assert obs.config.stage1 == (8, 4) and obs.config.stage2 == (2,)
    gru = make_observer("hybrid-gru", "stadtpilot-a6", hidden=32.0, min_speed_mps=3)
    assert type(gru.config.hidden) is int and type(gru.config.min_speed_mps) is float
    tcn = make_observer("hybrid-tcn", "stadtpilot-a6", dilations=[1, 2], head=[4])
    assert tcn.config.dilations == (1, 2) and tcn.config.head == (4,)


def test_presets_and_grids_are_read_without_torch():
    """The CLI's choices and the grid search's defaults come from the traits alone."""
    code = ("import sys, sideslip.observers as o; "
            "[(t.presets, t.grid) for t in map(o.observer_traits, o.observer_names())]; "
            "o.training_presets(); print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
