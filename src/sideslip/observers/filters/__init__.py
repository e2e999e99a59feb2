"""Model-based filters: the EKF on the dynamic bicycle model (``ekf-dbm``).

:mod:`.models` holds the process and measurement models as plain functions with their
analytic Jacobians, :mod:`.kernels` the numba loop, :mod:`.ekf` the observer class.
"""
