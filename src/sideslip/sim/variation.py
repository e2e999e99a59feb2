"""Randomised cars: the twin of a car varied over what its vehicle file cannot say.

A twin built from one set of parameters teaches an estimator that car exactly, including the
parts of it the vehicle file only guesses (the tyres above all). :func:`randomised_plant` draws
the plant of car ``index`` from :class:`CarVariation`: each parameter multiplied by a factor
uniform in its range, independently, from a generator seeded by (``seed``, ``index``) — a pure
function, so a twin of N cars is reproducible. Car 0 is the nominal car itself.

What is varied (and why; ranges are those of :data:`DEFAULT_VARIATION`):

* mass (load: passengers, fuel) and yaw inertia, CoG height, the CoG's position along the
  wheelbase (the sum l_f + l_r stays the wheelbase);
* each axle's tyre: lateral slip stiffness per load (``p_ky1``: tyre make, wear, pressure,
  temperature — the largest unknown) and shape factor (``p_cy1``);
* steering compliance (kinematics and elasto-kinematics the vehicle file does not hold), the
  roll gradient (suspension: the gravity share in a roll-fixed accelerometer).

Friction is varied already by the data set's weather draw, the sensors' bias, scale and noise
per recording by :mod:`.sensors`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..units import G_MPS2
from ..vehicle.dynamics import PlantParams
from ..vehicle.presets import VehicleParams


@dataclass(frozen=True)
class CarVariation:
    """Ranges (low, high) of the factors :func:`randomised_plant` draws (1: as nominal)."""

    mass: tuple[float, float] = (0.9, 1.15)
    yaw_inertia: tuple[float, float] = (0.85, 1.15)
    cog_height: tuple[float, float] = (0.85, 1.15)
    #: Factor on l_f (l_r = wheelbase − l_f).
    cog_position: tuple[float, float] = (0.95, 1.05)
    tyre_slip_stiffness: tuple[float, float] = (0.7, 1.3)
    tyre_shape: tuple[float, float] = (0.9, 1.1)
    steering_compliance: tuple[float, float] = (0.5, 1.5)
    #: The roll gradient itself, degrees per g (not a factor).
    roll_gradient_deg_per_g: tuple[float, float] = (2.5, 6.0)

    def describe(self) -> str:
        """The ranges in words (what an artifact's training data says)."""
        parts = [f"{f.name.replace('_', ' ')} ×{lo:g}–{hi:g}" if f.name !=
                 "roll_gradient_deg_per_g" else f"roll gradient {lo:g}–{hi:g} °/g"
                 for f in fields(self) for lo, hi in [getattr(self, f.name)]]
        return ", ".join(parts)


DEFAULT_VARIATION = CarVariation()


def randomised_plant(vehicle: VehicleParams, index: int, seed: int = 0,
                     variation: CarVariation = DEFAULT_VARIATION,
                     base: PlantParams | None = None) -> PlantParams:
    """The plant of car ``index`` of a randomised twin of ``vehicle`` (module docstring):
    ``base`` (default ``PlantParams(vehicle=vehicle)``) for ``index`` 0, else each parameter
    drawn from ``variation``."""
    plant = base or PlantParams(vehicle=vehicle)
    if index == 0:
        return plant
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 0xCA2]))

    def u(r: tuple[float, float]) -> float:
        return float(rng.uniform(*r))

    v = plant.vehicle
    lf = v.lf_m * u(variation.cog_position)
    car = v.replace(mass_kg=v.mass_kg * u(variation.mass),
                    yaw_inertia_kgm2=v.yaw_inertia_kgm2 * u(variation.yaw_inertia),
                    cog_height_m=v.cog_height_m * u(variation.cog_height),
                    lf_m=lf, lr_m=v.wheelbase_m - lf)
    tyres = [t.replace(p_ky1=t.p_ky1 * u(variation.tyre_slip_stiffness),
                       p_cy1=t.p_cy1 * u(variation.tyre_shape))
             for t in (plant.tire_front, plant.tire_rear)]
    return PlantParams(
        vehicle=car, tire_front=tyres[0], tire_rear=tyres[1],
        steering_compliance_rad_per_n=(plant.steering_compliance_rad_per_n
                                       * u(variation.steering_compliance)),
        roll_gradient_rad_per_mps2=math.radians(u(variation.roll_gradient_deg_per_g)) / G_MPS2,
        **{f.name: getattr(plant, f.name) for f in fields(plant)
           if f.name not in ("vehicle", "tire_front", "tire_rear",
                             "steering_compliance_rad_per_n", "roll_gradient_rad_per_mps2")})
