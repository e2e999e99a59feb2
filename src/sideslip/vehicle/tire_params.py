"""Magic Formula tire coefficients (PAC2002 naming), with their source.

The pure- and combined-slip coefficients are those that commonroad-vehicle-models 3.0.2 ships in
``vehiclemodels/parameters/parameters_tire.yaml`` ("tire parameters from ADAMS handbook";
Althoff & Würsching, *CommonRoad: Vehicle Models*, 2020, Tab. 7). That set leaves out the
vertical-load terms of PAC2002; the few we add for load dependence (``fz_nominal_n``,
``p_ky2``, ``p_dx2``, ``p_dy2``) and the relaxation lengths are typical passenger-car values and
are listed in ``assumptions``. Camber is taken as zero, so the camber-dependent shifts of the
source set vanish; the small horizontal shifts ``p_hx1``, ``r_hx1``, ``r_hy1`` and the vertical
shifts ``p_vx1``, ``r_vy*`` are left out so that the tire is left/right symmetric (a simulated
car should not pull to one side; their effect on forces is below 1 %).

The ADAMS/commonroad sign convention has ``p_ky1 < 0`` (lateral force opposite to the slip
angle in the SAE frame); here the slip angle is defined so that force and slip have the same
sign (see :mod:`sideslip.vehicle.tires`), so the magnitude ``|p_ky1|`` is used.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

SOURCE_COMMONROAD = ("commonroad-vehicle-models 3.0.2, vehiclemodels/parameters/"
                     "parameters_tire.yaml (ADAMS handbook PAC2002-style set; Althoff & "
                     "Würsching, 'CommonRoad: Vehicle Models', 2020, Tab. 7)")


@dataclass(frozen=True)
class TireParams:
    """Magic Formula coefficients of one tire (PAC2002 names, dimensionless unless stated)."""

    source: str
    # --- longitudinal, pure slip
    p_cx1: float = 1.6411
    p_dx1: float = 1.1739
    p_ex1: float = 0.46403
    p_kx1: float = 22.303
    # --- lateral, pure slip
    p_cy1: float = 1.3507
    p_dy1: float = 1.0489
    p_ey1: float = -0.0074722
    #: |p_ky1|: lateral slip stiffness per unit load at the nominal load, 1/rad.
    p_ky1: float = 21.92
    # --- combined slip (weighting functions G_xα, G_yκ)
    r_bx1: float = 13.276
    r_bx2: float = -13.778
    r_cx1: float = 1.2568
    r_ex1: float = 0.65225
    r_by1: float = 7.1433
    r_by2: float = 9.1916
    r_by3: float = -0.027856
    r_cy1: float = 1.0719
    r_ey1: float = -0.27572
    # --- load dependence (not in the source set; assumptions)
    #: Nominal vertical load F_z0, N (PAC2002 FNOMIN; 4000 N is the usual passenger-car value).
    fz_nominal_n: float = 4000.0
    #: Load at which K_y peaks, in units of F_z0 (PAC2002 PKY2; typical 1.5-2.5).
    p_ky2: float = 2.0
    #: Friction decrease with load: µ = p_d1 (1 + p_d2 dfz), dfz = (Fz - Fz0)/Fz0 (PDX2, PDY2).
    p_dx2: float = -0.08
    p_dy2: float = -0.10
    # --- transient
    #: Lateral relaxation length σ_y, m (first-order slip-angle lag; Pacejka, Tire and Vehicle
    #: Dynamics, 3rd ed., §7.2: about 0.5-1 m for a passenger-car tire).
    relaxation_length_y_m: float = 0.55
    # --- scaling (PAC2002 λ factors); road friction is passed separately
    lambda_ky: float = 1.0
    assumptions: tuple[str, ...] = field(default=(
        "fz_nominal_n", "p_ky2", "p_dx2", "p_dy2", "relaxation_length_y_m"))

    def replace(self, **changes: object) -> TireParams:
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    def to_array(self) -> NDArray[np.float64]:
        """Coefficients in the order of :data:`TIRE_FIELDS` (for the compiled kernels)."""
        return np.array([float(getattr(self, n)) for n in TIRE_FIELDS], dtype=np.float64)


#: Order of :meth:`TireParams.to_array`; the kernels in :mod:`sideslip.vehicle.tires` index it.
TIRE_FIELDS: tuple[str, ...] = (
    "p_cx1", "p_dx1", "p_ex1", "p_kx1",
    "p_cy1", "p_dy1", "p_ey1", "p_ky1",
    "r_bx1", "r_bx2", "r_cx1", "r_ex1",
    "r_by1", "r_by2", "r_by3", "r_cy1", "r_ey1",
    "fz_nominal_n", "p_ky2", "p_dx2", "p_dy2", "relaxation_length_y_m", "lambda_ky",
)

#: The commonroad-vehicle-models set with our load-dependence assumptions.
COMMONROAD_PAC2002 = TireParams(source=SOURCE_COMMONROAD)
