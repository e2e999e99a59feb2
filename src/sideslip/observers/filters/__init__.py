"""Model-based filters: the EKF on the dynamic bicycle model (``ekf-dbm``).

:mod:`.models` holds the model (process and measurement functions with their analytic
Jacobians, its noise and named parameters), :mod:`.kalman` the model-independent EKF algebra
(predict, update), :mod:`.kernels` the compiled loop that composes them, :mod:`.tuning` the
parameter search of ``fit``, :mod:`.ekf` the observer class.
"""
