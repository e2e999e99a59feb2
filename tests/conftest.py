"""Shared fixtures. Fixtures are generated in code; real logs only via ../shared/data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sideslip.signals import Recording, RecordingMeta

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def pytest_sessionstart(session: pytest.Session) -> None:
    """Drop numba caches of the package's kernels built from other sources than today's,
    before any test compiles them (``sideslip.kernels.cache.refresh_kernel_cache``)."""
    from sideslip.kernels.cache import refresh_kernel_cache

    refresh_kernel_cache()


#: Python source that makes torch, numba and scipy unimportable, for a fresh interpreter that
#: checks a consumer needs none of them (prepend it to the script run with ``python -c``).
BLOCK_HEAVY_IMPORTS = """
import sys

class Blocked:
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in ("torch", "numba", "scipy"):
            raise ImportError(f"{name} is blocked in this test")
        return None

sys.meta_path.insert(0, Blocked())
"""


def shared_path(*parts: str) -> Path:
    """A path below ../shared/data, or skip the test with a message when it is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real logs not available at {p} (they live in ../shared/data beside the "
                    "project; CI has them)")
    return p


def commonroad_mb_rk4(speed_mps: float, steer_rate_radps: np.ndarray,
                      h_s: float) -> np.ndarray:
    """The commonroad multi-body model (parameters_vehicle2) from straight driving at
    ``speed_mps``, integrated by classic RK4 with step ``h_s`` under the steering-rate input
    ``steer_rate_radps`` per step (no acceleration): its states after every step, (n, 29).
    The independent reference of tests/test_dynamics.py and benchmarks/bench_simulator.py."""
    from vehiclemodels.init_mb import init_mb
    from vehiclemodels.parameters_vehicle2 import parameters_vehicle2
    from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb

    p = parameters_vehicle2()
    x = np.array(init_mb([0, 0, 0, speed_mps, 0, 0, 0], p), dtype=float)
    out = np.empty((len(steer_rate_radps), x.size))
    for k, rate in enumerate(steer_rate_radps):
        u = [float(rate), 0.0]

        def f(xx: np.ndarray, u: list[float] = u) -> np.ndarray:
            return np.array(vehicle_dynamics_mb(xx, u, p))

        k1 = f(x)
        k2 = f(x + h_s / 2 * k1)
        k3 = f(x + h_s / 2 * k2)
        k4 = f(x + h_s * k3)
        x = x + h_s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[k] = x
    return out


def turning_recording(n: int = 3000, rate_hz: float = 50.0, v_mps: float = 15.0,
                      seed: int = 0, name: str = "synthetic", vehicle: str = "stadtpilot-a6",
                      amplitude_rad: float = 0.04, period_s: float = 8.0) -> Recording:
    """A physically consistent drive: sinusoidal steering at constant speed.

    Kinematic relations hold (ay = v·r, r = v·δ/L), so validation passes; β_ref is the
    kinematic value plus a speed-dependent term so observers have something to learn.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate_hz
    L, lr = 2.712, 1.578
    delta = amplitude_rad * np.sin(2 * np.pi * t / period_s)
    r = v_mps * delta / L
    ay = v_mps * r
    beta = np.arctan(lr * np.tan(delta) / L) - 0.004 * ay
    chans = {
        "ax_mps2": 0.05 * rng.standard_normal(n),
        "ay_mps2": ay + 0.05 * rng.standard_normal(n),
        "yaw_rate_radps": r + 0.002 * rng.standard_normal(n),
        "steer_angle_rad": delta,
        "wheel_speed_fl_mps": np.full(n, v_mps), "wheel_speed_fr_mps": np.full(n, v_mps),
        "wheel_speed_rl_mps": np.full(n, v_mps), "wheel_speed_rr_mps": np.full(n, v_mps),
        "vx_ref_mps": v_mps * np.cos(beta), "vy_ref_mps": v_mps * np.sin(beta),
        "beta_ref_rad": beta,
    }
    return Recording(t, chans, RecordingMeta(name=name, source="test", vehicle=vehicle,
                                             rate_hz=rate_hz))


@pytest.fixture
def turning() -> Recording:
    return turning_recording()


#: The arguments of ``dask`` that start the session's cluster (:func:`dask_scheduler`): the
#: scheduler, and after ``worker ADDRESS`` the worker. They are docs/fleet.md's two lines with
#: a free port, this host, no dashboard and one worker process (tests/test_docs_commands.py
#: holds the page to them).
DASK_SCHEDULER_ARGS = ("scheduler", "--port", "0", "--no-dashboard", "--host", "127.0.0.1")
DASK_WORKER_ARGS = ("--nworkers", "1", "--nthreads", "1", "--no-dashboard")


@pytest.fixture(scope="session")
def dask_scheduler(tmp_path_factory: pytest.TempPathFactory):
    """The address of a Dask cluster started with Dask's own commands (``dask scheduler``, one
    ``dask worker`` process of one thread), as a user starts one; stopped after the session.
    Skips where the fleet extra or the ``dask`` command is missing, or the cluster does not
    start within 30 s."""
    pytest.importorskip("dask.distributed", reason="the fleet extra (dask) is not installed")
    import re
    import shutil
    import signal
    import subprocess
    import time

    from dask.distributed import Client

    dask = shutil.which("dask")
    if dask is None:
        pytest.skip("the dask command is not on PATH")
    logs = tmp_path_factory.mktemp("dask")

    def start(cmd: list[str], name: str) -> subprocess.Popen:
        return subprocess.Popen(cmd, stdout=(logs / name).open("w"), stderr=subprocess.STDOUT)

    sched = start([dask, *DASK_SCHEDULER_ARGS], "scheduler.log")
    worker = None
    try:
        address, deadline = None, time.monotonic() + 30
        while address is None and time.monotonic() < deadline and sched.poll() is None:
            m = re.search(r"Scheduler at:\s+(tcp://\S+)", (logs / "scheduler.log").read_text())
            address = m.group(1) if m else None
            time.sleep(0.2)
        if address is None:
            pytest.skip("dask scheduler did not start within 30 s: "
                        + (logs / "scheduler.log").read_text()[-300:])
        worker = start([dask, "worker", address, *DASK_WORKER_ARGS], "worker.log")
        with Client(address, timeout=30) as client:
            try:
                client.wait_for_workers(1, timeout=30)
            except TimeoutError:
                pytest.skip("dask worker did not start within 30 s: "
                            + (logs / "worker.log").read_text()[-300:])
        yield address
    finally:
        for p in (worker, sched):
            if p is not None:
                p.send_signal(signal.SIGINT)
        for p in (worker, sched):
            if p is not None:
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
