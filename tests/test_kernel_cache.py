"""numba's cache of the package's kernels is dropped when any of their sources changes."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from numba.core import config

import sideslip
from sideslip.kernels.cache import (
    KERNEL_MODULES,
    STAMP_NAME,
    cache_folders,
    drop_stale_cache,
    kernel_sources,
)


@pytest.fixture
def sources(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    monkeypatch.setattr(config, "CACHE_DIR", "")  # the in-tree __pycache__ only
    a, b = tmp_path / "tires.py", tmp_path / "integrate.py"
    a.write_text("X = 1\n")
    b.write_text("Y = 2\n")
    (tmp_path / "__pycache__").mkdir()
    return [a, b]


def _cache_file(folder: Path, name: str) -> Path:
    f = folder / "__pycache__" / name
    f.write_bytes(b"cached")
    return f


def test_a_changed_source_drops_the_cache_of_every_kernel_source(sources: list[Path]) -> None:
    folder = sources[0].parent
    own = [_cache_file(folder, "integrate.simulate_packed-204.py311.nbi"),
           _cache_file(folder, "integrate.simulate_packed-204.py311.0.nbc"),
           _cache_file(folder, "tires._mf-10.py311.nbi")]
    other = _cache_file(folder, "monitor._kernel-99.py311.nbi")  # not a kernel source
    # no stamp yet: the cache cannot be trusted
    assert sorted(drop_stale_cache(sources)) == sorted(own)
    assert other.is_file() and (folder / "__pycache__" / STAMP_NAME).is_file()
    # unchanged sources: the cache is kept
    again = _cache_file(folder, "integrate.simulate_packed-204.py311.nbi")
    assert drop_stale_cache(sources) == []
    assert again.is_file()
    # a change in the callee's file (tires) drops the caller's cache (integrate) too
    sources[0].write_text("X = 3\n")
    assert drop_stale_cache(sources) == [again]
    assert other.is_file()


def test_the_kernel_sources_are_the_compiled_modules() -> None:
    """Every module of the package that compiles a function is a kernel source."""
    package = Path(sideslip.__file__).parent
    compiled = {".".join(("sideslip", *f.relative_to(package).with_suffix("").parts))
                for f in package.rglob("*.py")
                if re.search(r"^\s*@(numba\.)?(njit|jit|vectorize)\b|@overload\(",
                             f.read_text(), re.M)}
    assert compiled <= set(KERNEL_MODULES), sorted(compiled - set(KERNEL_MODULES))
    paths = kernel_sources()
    assert [p.stem for p in paths] == [m.rsplit(".", 1)[1] for m in KERNEL_MODULES]
    assert all(p.is_file() and p.suffix == ".py" for p in paths)


def test_the_numba_cache_dir_folder_is_the_one_numba_uses(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    caching = pytest.importorskip("numba.core.caching")
    locator = getattr(caching, "UserProvidedCacheLocator", None)
    if locator is None:
        pytest.skip("numba without UserProvidedCacheLocator")
    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path / "numba-cache"))
    src = kernel_sources()[-1]
    expected = tmp_path / "numba-cache" / locator.get_suitable_cache_subpath(str(src))
    assert cache_folders(src) == [src.parent / "__pycache__", expected]


# ------------------------------------------------------------------ who refreshes, and when
def test_constructing_any_registered_observer_touches_no_file(monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    """Constructors only store configuration: not even the once-per-process cache refresh
    (the entry points that compute run it, below)."""
    import builtins
    import io
    import os

    from sideslip.kernels import cache
    from sideslip.observers.registry import make_observer, observer_class, observer_names
    from sideslip.vehicle.presets import get_vehicle

    vehicle = get_vehicle("stadtpilot-a6")
    for name in observer_names():
        observer_class(name)  # imported before the file system is closed

    def touched(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"a constructor touched the file system: {args}")

    monkeypatch.setattr(cache, "_refreshed", False)
    monkeypatch.setattr(cache, "drop_stale_cache", touched)
    for module, attr in ((builtins, "open"), (io, "open"), (os, "open"), (os, "mkdir"),
                         (os, "unlink"), (os, "replace")):
        monkeypatch.setattr(module, attr, touched)
    built = [make_observer(name, vehicle) for name in observer_names()]
    monkeypatch.undo()
    assert [o.name for o in built] == list(observer_names())


@pytest.mark.parametrize("entry", ["fit", "estimate", "step", "monitored estimate",
                                   "monitored step", "load"])
def test_the_entry_points_refresh_the_cache_before_their_first_compiled_call(
        entry: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Each public entry point that computes refreshes numba's cache before the first
    compiled call it makes: the input monitor's (fit's limits, the monitored view, the
    monitor's batch and streaming kernels) or the observer's own computation."""
    from conftest import turning_recording
    from sideslip.kernels import cache
    from sideslip.observers import Monitored, base, load_observer, make_observer, monitoring
    from sideslip.observers.kinematic import KinematicObserver

    rec = turning_recording(n=600)
    sample = {k: float(rec[k][0]) for k in rec.names} | {"t_s": float(rec.t_s[0])}
    fitted = make_observer("kinematic", "stadtpilot-a6").fit([rec])
    path = fitted.save(tmp_path / "k.sideslip")
    events: list[str] = []
    monkeypatch.setattr(cache, "drop_stale_cache", lambda sources: events.append("refresh") or [])
    monkeypatch.setattr(cache, "_refreshed", False)

    def compiled(module: object, attr: str) -> None:
        real = getattr(module, attr)

        def spy(*args: object, **kwargs: object) -> object:
            events.append(attr)
            return real(*args, **kwargs)
        monkeypatch.setattr(module, attr, spy)

    compiled(base, "fit_thresholds")
    compiled(base, "input_faults")
    compiled(monitoring, "input_faults")
    compiled(monitoring, "input_faults_and_residuals")
    compiled(monitoring, "InputMonitor")
    compiled(KinematicObserver, "_estimate")
    compiled(KinematicObserver, "_step")
    fresh = make_observer("kinematic", "stadtpilot-a6")
    assert events == []  # the constructor refreshes nothing
    if entry == "fit":
        fresh.fit([rec])
    elif entry == "estimate":
        fitted.estimate(rec)
    elif entry == "step":
        fitted.step(sample)
    elif entry == "monitored estimate":
        Monitored(fitted).estimate(rec)
    elif entry == "monitored step":
        Monitored(fitted).step(sample)
    else:
        load_observer(path).estimate(rec)
    assert events[0] == "refresh" and events.count("refresh") == 1, events
    assert len(events) > 1, events  # and it did compute
