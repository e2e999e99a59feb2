"""Vehicle parameter sets: frozen, SI, each with its cited source.

A user describes their own car in a TOML file with the same field names
(:meth:`VehicleParams.to_toml` writes one to start from). Values not known from the cited source
are listed in ``assumptions`` so that nobody mistakes them for measurements.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import tomli_w

from ..errors import VehicleError

DrivenAxle = Literal["front", "rear", "all"]


@dataclass(frozen=True)
class VehicleParams:
    """Parameters of a vehicle for models and observers. All SI."""

    name: str
    #: Citation of where the values come from.
    source: str
    #: Total mass, kg.
    mass_kg: float
    #: Distance CoG -> front axle, m.
    lf_m: float
    #: Distance CoG -> rear axle, m.
    lr_m: float
    #: Front track width, m.
    track_front_m: float
    #: Rear track width, m.
    track_rear_m: float
    #: Yaw moment of inertia about the CoG, kg m².
    yaw_inertia_kgm2: float
    #: CoG height above ground, m.
    cog_height_m: float
    #: Effective rolling radius, m.
    wheel_radius_m: float
    #: Steering-wheel angle / road-wheel angle, dimensionless.
    steering_ratio: float
    #: Front axle cornering stiffness (both tires), N/rad.
    cornering_stiffness_front_npr: float
    #: Rear axle cornering stiffness (both tires), N/rad.
    cornering_stiffness_rear_npr: float
    #: Nominal (dry) tire-road friction coefficient.
    mu_nominal: float = 1.0
    #: Which axle is driven (decides which wheel speeds are free of drive slip).
    driven_axle: DrivenAxle = "front"
    #: Zero offset of the logged steering angle, rad of road-wheel angle (left positive): the
    #: ``steer_angle_rad`` a log reads while the front wheels point straight ahead. Observers
    #: see δ = steer_angle_rad − steer_offset_rad, applied once to a recording by
    #: :func:`sideslip.signals.calibration.apply_steer_offset`; ``sideslip identify`` estimates it.
    steer_offset_rad: float = 0.0
    #: Field names whose values are assumptions, not from the cited source.
    assumptions: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        positive = ("mass_kg", "lf_m", "lr_m", "track_front_m", "track_rear_m",
                    "yaw_inertia_kgm2", "cog_height_m", "wheel_radius_m", "steering_ratio",
                    "cornering_stiffness_front_npr", "cornering_stiffness_rear_npr", "mu_nominal")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise VehicleError(f"vehicle {self.name!r}: {name} must be a positive finite "
                                   f"number in SI units, got {v!r}")
        if not (isinstance(self.steer_offset_rad, int | float) and math.isfinite(self.steer_offset_rad)
                and abs(self.steer_offset_rad) < 0.35):
            raise VehicleError(f"vehicle {self.name!r}: steer_offset_rad must be a finite road-wheel "
                               f"angle in rad below 0.35 (20°), got {self.steer_offset_rad!r}; "
                               "is it in degrees, or a steering-wheel angle?")
        if self.driven_axle not in ("front", "rear", "all"):
            raise VehicleError(f"vehicle {self.name!r}: driven_axle must be front, rear or all, "
                               f"got {self.driven_axle!r}")
        if not 1.5 < self.wheelbase_m < 5.0:
            raise VehicleError(f"vehicle {self.name!r}: wheelbase lf+lr = {self.wheelbase_m:.3f} m "
                               "is implausible for a car (expected 1.5-5 m); are lf/lr in metres?")
        unknown = set(self.assumptions) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise VehicleError(f"vehicle {self.name!r}: assumptions name unknown fields {unknown}")

    @property
    def wheelbase_m(self) -> float:
        return self.lf_m + self.lr_m

    @property
    def understeer_gradient_rad_per_mps2(self) -> float:
        """Linear-bicycle understeer gradient K = m/L · (lr/Cf − lf/Cr), rad/(m/s²).

        Steady state: δ = L/R + K·ay (Gillespie, Fundamentals of Vehicle Dynamics, eq. 6-15).
        """
        m, L = self.mass_kg, self.wheelbase_m
        return m / L * (self.lr_m / self.cornering_stiffness_front_npr
                        - self.lf_m / self.cornering_stiffness_rear_npr)

    def replace(self, **changes: Any) -> VehicleParams:
        return dataclasses.replace(self, **changes)

    def parameter_differences(self, other: VehicleParams, rel_tol: float = 1e-9) -> list[str]:
        """The parameters in which ``other`` differs, as ``"field a != b"`` lines.

        Every field counts except the descriptive ``name``, ``source`` and ``assumptions``:
        two files of the same car with other names or citations describe the same vehicle.
        Numbers are equal within ``rel_tol`` (relative).
        """
        out = []
        for f in dataclasses.fields(self):
            if f.name in ("name", "source", "assumptions"):
                continue
            a, b = getattr(self, f.name), getattr(other, f.name)
            same = (math.isclose(a, b, rel_tol=rel_tol, abs_tol=0.0)
                    if isinstance(a, int | float) and isinstance(b, int | float) else a == b)
            if not same:
                out.append(f"{f.name} {a!r} != {b!r}")
        return out

    def same_parameters(self, other: VehicleParams) -> bool:
        """Whether ``other`` has the same parameters (see :meth:`parameter_differences`)."""
        return not self.parameter_differences(other)

    # ------------------------------------------------------------------ TOML
    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["assumptions"] = list(self.assumptions)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, origin: str = "dict") -> VehicleParams:
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = set(d) - set(fields)
        if unknown:
            raise VehicleError(f"{origin}: unknown vehicle field(s) {sorted(unknown)}; "
                               f"known: {sorted(fields)}")
        required = [n for n, f in fields.items()
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
        missing = [n for n in required if n not in d]
        if missing:
            raise VehicleError(f"{origin}: missing vehicle field(s) {missing} (SI units; see "
                               "`VehicleParams` for their meaning)")
        kw = dict(d)
        kw["assumptions"] = tuple(kw.get("assumptions", ()))
        for n, v in kw.items():
            if n not in ("name", "source", "driven_axle", "assumptions") and isinstance(v, int):
                kw[n] = float(v)
        return cls(**kw)

    def to_toml(self, path: str | Path) -> None:
        Path(path).write_text(tomli_w.dumps({"vehicle": self.to_dict()}))

    @classmethod
    def from_toml(cls, path: str | Path) -> VehicleParams:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise VehicleError(f"cannot read vehicle file {p}: {e}") from e
        if "vehicle" not in data:
            raise VehicleError(f"{p}: expected a [vehicle] table")
        return cls.from_dict(data["vehicle"], origin=str(p))


STADTPILOT_A6 = VehicleParams(
    name="stadtpilot-a6",
    source=("Bou Ghosn, Nolte, Polack, de La Fortelle, 'A Robust Hybrid Observer for Side-slip "
            "Angle Estimation', Table I (Audi A6 Avant C7, TU Braunschweig Stadtpilot)"),
    mass_kg=1578.0, lf_m=1.134, lr_m=1.578, track_front_m=1.513, track_rear_m=1.513,
    yaw_inertia_kgm2=2924.0,
    # Not in Table I: typical values for a mid-size estate car, marked as assumptions.
    cog_height_m=0.55,  # mid-size estate, loaded with measurement equipment
    wheel_radius_m=0.334,  # 225/55 R17 nominal
    steering_ratio=15.8,  # A6 C7 standard (non-dynamic) steering, about 15.8:1
    cornering_stiffness_front_npr=1.2e5,
    cornering_stiffness_rear_npr=1.5e5,
    mu_nominal=1.0,
    driven_axle="front",
    assumptions=("track_rear_m", "cog_height_m", "wheel_radius_m", "steering_ratio",
                 "cornering_stiffness_front_npr", "cornering_stiffness_rear_npr", "mu_nominal",
                 "driven_axle"),
)

REVS_250LM = VehicleParams(
    name="revs-250lm",
    source=("Leanza, Reina, Blanco-Claraco, 'A factor-graph-based approach to vehicle sideslip "
            "angle estimation', Sensors 21(16):5409, 2021; repository MBDS/sideslip-angle-"
            "vehicle-estimation (Ferrari 250 LM of the Stanford REVS program), parameters as "
            "used there: m 982 kg, lf 1.33 m, lr 1.07 m, track 1.35 m, h 1.115 m (as given), "
            "Iz = m/12 (1.7² + 4.09²), Cf 7.0e4, Cr 1.2e5 N/rad"),
    mass_kg=982.0, lf_m=1.33, lr_m=1.07, track_front_m=1.35, track_rear_m=1.35,
    yaw_inertia_kgm2=982.0 / 12.0 * (1.7**2 + 4.09**2),
    cog_height_m=1.115,  # as given by the source; implausibly high for a race car
    wheel_radius_m=0.33, steering_ratio=16.0,
    cornering_stiffness_front_npr=7.0e4, cornering_stiffness_rear_npr=1.2e5,
    mu_nominal=1.0, driven_axle="rear",
    assumptions=("wheel_radius_m", "steering_ratio", "mu_nominal"),
)

ME227_2021 = VehicleParams(
    name="me227-2021",
    source=("Stanford ME227 (2021) research vehicle logs, struct params.vehicle inside "
            "group*_2021-05-15_aa.mat (repository rbalexan/vehicle-state-estimation, commit "
            "89e3d743): m 1776.2, a 1.194, b 1.437, Izz 3587, trackFront 1.54, trackRear 1.52, "
            "hcg 0.55, Re 0.318, Cf 127130, Cr 171260, muF 1.03, steerRatioMod 12.33, "
            "driveDistro [1 0]"),
    mass_kg=1776.2, lf_m=1.194, lr_m=1.437, track_front_m=1.54, track_rear_m=1.52,
    yaw_inertia_kgm2=3587.0, cog_height_m=0.55, wheel_radius_m=0.318, steering_ratio=12.33,
    cornering_stiffness_front_npr=127130.0, cornering_stiffness_rear_npr=171260.0,
    mu_nominal=1.03, driven_axle="front",
)

PRESETS: dict[str, VehicleParams] = {p.name: p for p in (STADTPILOT_A6, REVS_250LM, ME227_2021)}


def get_vehicle(name_or_path: str | Path | VehicleParams) -> VehicleParams:
    """A preset by name, or a vehicle TOML file by path."""
    if isinstance(name_or_path, VehicleParams):
        return name_or_path
    key = str(name_or_path)
    if key in PRESETS:
        return PRESETS[key]
    p = Path(key)
    if p.suffix == ".toml" or p.exists():
        return VehicleParams.from_toml(p)
    raise VehicleError(f"unknown vehicle {key!r}: use one of {', '.join(PRESETS)} or a path to a "
                       "vehicle TOML file (see docs/logs.md, 'Bring your own log')")
