"""Learned observers: the paper's hybrid MLP (and its stage-1 ablation), the hybrid GRU and
the hybrid TCN (:mod:`.tcn`: a causal convolution correcting the EKF-DBM).

Importing this package imports torch; the registry (:mod:`sideslip.observers.registry`)
imports the observer modules lazily, so physics-only users never pay for it.
"""

from .gru import HybridGRUObserver
from .mlp import HybridMLPObserver, HybridMLPStage1Observer
from .networks import HybridGRU, HybridMLP

__all__ = ["HybridGRU", "HybridGRUObserver", "HybridMLP", "HybridMLPObserver",
           "HybridMLPStage1Observer"]
