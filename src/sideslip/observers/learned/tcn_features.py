"""The hybrid TCN's input features, described once: their names and order, their parity under
the mirror map S, and the floor of the filter's σ in its log. Read by the observer
(:mod:`.tcn`, which computes them in NumPy) and by the ONNX graph
(:mod:`sideslip.export.tcn_graph`, which computes them as operators)::

    f = [measurements (the observer's channels), β_kin, β̇_kin,
         β̂_EKF, ln max(σ_EKF, SIGMA_FILTER_FLOOR_RAD), C_f/C_f,nom, C_r/C_r,nom,
         ν_ay, ν_r (0 without an update), dynamic mode (1 or 0)]      (the last seven:
                                                                       ``ekf_features``)
"""

from __future__ import annotations

from ...signals.mirror import ODD_CHANNELS

#: The model-derived columns after the measurements: β_kin (eq. 1) and β̇_kin (Graber).
KINEMATIC_FEATURES: tuple[str, ...] = ("beta_kin_rad", "beta_dot_kin_radps")
#: The filter's outputs used as inputs, in order.
EKF_FEATURES: tuple[str, ...] = (
    "ekf_beta_rad", "ekf_log_sigma", "ekf_cf_rel", "ekf_cr_rel", "ekf_innovation_ay_mps2",
    "ekf_innovation_yaw_rate_radps", "ekf_dynamic")
#: The feature columns that change sign under S (with the odd measurement channels).
ODD_FEATURES: frozenset[str] = ODD_CHANNELS | {
    "beta_kin_rad", "beta_dot_kin_radps", "ekf_beta_rad", "ekf_innovation_ay_mps2",
    "ekf_innovation_yaw_rate_radps"}
#: The floor of the filter's σ in its feature ln σ_EKF, rad (σ is 0 before its first update).
SIGMA_FILTER_FLOOR_RAD = 1e-6


def feature_names(channels: tuple[str, ...], ekf_features: bool) -> tuple[str, ...]:
    """The columns of f in order: ``channels``, then :data:`KINEMATIC_FEATURES`, then (with
    ``ekf_features``) :data:`EKF_FEATURES`."""
    return (*channels, *KINEMATIC_FEATURES, *(EKF_FEATURES if ekf_features else ()))
