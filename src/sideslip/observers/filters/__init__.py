"""Model-based filters: the EKF on the dynamic bicycle model (``ekf-dbm``).

:mod:`.dbm_symbolic` writes the model's equations once (generated into :mod:`.dbm_generated`,
Jacobians derived), :mod:`.models` holds the model as the filter uses it (transition, noise,
restarts, named parameters; bound to the loop as :data:`.models.DBM_FILTER`), :mod:`.layout`
the vector layouts, :mod:`.kalman` the model-independent EKF algebra (predict, update),
:mod:`.kernels` the compiled loop that composes them around an injected model
(:func:`.kernels.make_loop`), :mod:`.tuning` the parameter search of ``fit``, :mod:`.ekf` the
observer class.
"""
