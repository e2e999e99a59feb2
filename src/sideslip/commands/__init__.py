"""What the ``sideslip`` commands do, as library calls (the command line only parses).

One function per command: it reads the logs, resolves the vehicle, runs the observers through
the library and returns what the command prints (or writes files). Progress goes to a ``log``
callable. Heavy modules (torch, the simulator, matplotlib, onnx) are imported by the
function that needs them.
"""

from .benchmarking import BenchmarkRun, benchmark
from .common import Log, Trained, protocol_config, read_logs, vehicle_for
from .data import Identified, Simulated, data_summary, identify, plot_dataset, simulate
from .fleet import DriveResult, FleetEstimated, estimate_fleet, is_fleet_output
from .fleet_evaluate import FleetEvaluation, evaluate_fleet
from .fleet_train import train_fleet
from .scoring import Estimated, estimate, evaluate, export, train, tune

__all__ = [
    "BenchmarkRun", "DriveResult", "Estimated", "FleetEstimated", "FleetEvaluation",
    "Identified", "Log", "Simulated", "Trained", "benchmark", "data_summary", "estimate",
    "estimate_fleet", "evaluate", "evaluate_fleet", "export", "identify", "is_fleet_output",
    "plot_dataset", "protocol_config", "read_logs", "simulate", "train", "train_fleet", "tune",
    "vehicle_for",
]
