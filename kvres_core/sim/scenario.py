"""Scenarios: which poses a simulated dataset holds, when, and what makes each one hard.

A mission (``mission_plan``) spreads poses over sols 0-900 with a dense training sol, half
resolution before sol 160 and full after, data-set tags ``alpha``/``beta``/``gamma`` by mission
phase, a local time, a temperature, and the rover's attitude at each site (the rover drives to
a new site every ``sols_per_site`` sols). A lab session (``lab_plan``) is a grid of arm
positions times tool orientations on a bench, at one sol and room temperature.

Each pose also draws its nuisances with the frequencies of :class:`NuisanceRates`: a specular
glint on the plate, saturation, a shadow across the plate, partial occlusion, dust and low
contrast; ``edge_on`` and ``out_of_view`` poses come from the pose sampler. The names land in
truth.json.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kvres_core.errors import ConfigurationError
from kvres_core.sim.background import Site
from kvres_core.sim.imaging import Exposure
from kvres_core.sim.pose_scene import PlateLook
from kvres_core.sim.scene import Lighting

__all__ = [
    "NUISANCES",
    "NuisanceRates",
    "PosePlan",
    "draw_look",
    "mission_schedule",
    "sun_direction",
]


NUISANCES = (
    "specular",
    "saturation",
    "shadow",
    "occlusion",
    "dust",
    "low_contrast",
    "edge_on",
    "out_of_view",
)


@dataclass(frozen=True)
class NuisanceRates:
    """Probability of each nuisance per pose (``edge_on``/``out_of_view``: fraction of poses)."""

    specular: float = 0.08
    saturation: float = 0.04
    shadow: float = 0.08
    occlusion: float = 0.05
    dust: float = 0.06
    low_contrast: float = 0.05
    edge_on: float = 0.05
    out_of_view: float = 0.04

    def __post_init__(self) -> None:
        for name in NUISANCES:
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigurationError(f"nuisance rate {name} is {value!r}, expected 0..1")

    @classmethod
    def none(cls) -> NuisanceRates:
        return cls(**dict.fromkeys(NUISANCES, 0.0))

    def scaled(self, factor: float) -> NuisanceRates:
        """Every rate times ``factor`` (a challenge set: ``NuisanceRates().scaled(2.5)``)."""
        return NuisanceRates(**{name: getattr(self, name) * factor for name in NUISANCES})


@dataclass(frozen=True)
class PosePlan:
    """Everything about one pose except its joint angles."""

    pose_id: str
    sol: int
    resolution: str
    lmst_h: float
    data_set: str
    temperature_c: float
    attitude_rad: tuple[float, float]
    site: Site
    lighting: Lighting
    look: PlateLook
    exposures: tuple[Exposure, Exposure]
    nuisances: tuple[str, ...] = field(default=())


def sun_direction(lmst_h: float, *, latitude_rad: float = -0.03) -> tuple[float, float, float]:
    """Unit vector to the sun in a rover frame facing north-east, at local solar time ``lmst_h``.

    A crude ephemeris: hour angle 15 degrees per hour from noon, declination zero; enough to
    move shadows and glints through the day.
    """
    hour = np.radians(15.0 * (lmst_h - 12.0))
    elevation = np.arcsin(np.cos(latitude_rad) * np.cos(hour))
    azimuth = np.arctan2(np.sin(hour), -np.sin(latitude_rad) * np.cos(hour)) + np.radians(135.0)
    vec = (
        np.cos(elevation) * np.cos(azimuth),
        np.cos(elevation) * np.sin(azimuth),
        -np.sin(elevation),
    )
    return (float(vec[0]), float(vec[1]), float(vec[2]))


def draw_look(
    rates: NuisanceRates, rng: np.random.Generator, plate_radius_m: float, noise: bool
) -> tuple[PlateLook, tuple[Exposure, Exposure], tuple[str, ...]]:
    """Draw one pose's image-level nuisances: the plate's look and both exposures."""
    names: list[str] = []
    draws = rng.uniform(size=6)
    highlight = shadow = occluder = None
    contrast = 1.0
    scale = float(rng.uniform(0.85, 1.15))
    haze = 0.0
    if draws[0] < rates.specular:
        names.append("specular")
        r = plate_radius_m
        highlight = (
            float(rng.uniform(-0.6, 0.6) * r),
            float(rng.uniform(-0.6, 0.6) * r),
            float(rng.uniform(0.08, 0.25) * r),
            float(rng.uniform(0.8, 2.0)),
        )
    if draws[1] < rates.saturation:
        names.append("saturation")
        scale *= float(rng.uniform(2.0, 3.0))
    if draws[2] < rates.shadow:
        names.append("shadow")
        shadow = (
            float(rng.uniform(0, 2 * np.pi)),
            float(rng.uniform(-0.5, 0.5) * plate_radius_m),
            float(rng.uniform(0.0, 0.3)),
        )
    if draws[3] < rates.occlusion:
        names.append("occlusion")
        occluder = float(rng.uniform(0.2, 0.6))
    if draws[4] < rates.dust:
        names.append("dust")
        contrast = float(rng.uniform(0.25, 0.5))
        haze = float(rng.uniform(0.08, 0.2))
    if draws[5] < rates.low_contrast:
        names.append("low_contrast")
        scale *= float(rng.uniform(0.1, 0.2))
    look = PlateLook(contrast_scale=contrast, highlight=highlight, shadow=shadow, occluder=occluder)
    # the two cameras of a pair share the exposure command; gains differ by a percent or two
    pair = tuple(
        Exposure(scale=scale * float(rng.uniform(0.98, 1.02)), haze=haze, noise=noise)
        for _ in range(2)
    )
    return look, (pair[0], pair[1]), tuple(names)


def mission_schedule(
    n_poses: int,
    rng: np.random.Generator,
    *,
    sol_max: int = 900,
    training_sol: int = 45,
    training_fraction: float = 0.2,
    half_before_sol: int = 160,
    resolution: str = "mixed",
    sols_per_site: int = 60,
) -> list[dict[str, object]]:
    """Sol, resolution, data set, time, temperature and site index of each mission pose.

    Sorted by sol. ``resolution`` is ``"mixed"`` (half before ``half_before_sol``), ``"full"``
    or ``"half"``.
    """
    if resolution not in ("mixed", "full", "half"):
        raise ConfigurationError(f"resolution is {resolution!r}, expected full, half or mixed")
    n_train = round(training_fraction * n_poses) if n_poses >= 5 else 0
    sols = np.sort(
        np.concatenate(
            [
                np.full(n_train, training_sol),
                rng.integers(0, sol_max + 1, n_poses - n_train),
            ]
        )
    )
    out = []
    for k, sol in enumerate(sols.tolist()):
        if n_train and sol == training_sol and k < n_train + np.sum(sols < training_sol):
            data_set = "training"
        else:
            data_set = (
                "alpha" if sol < sol_max / 3 else ("beta" if sol < 2 * sol_max / 3 else "gamma")
            )
        res = resolution if resolution != "mixed" else ("half" if sol < half_before_sol else "full")
        lmst = float(rng.uniform(10.0, 15.0))
        season = np.cos(2.0 * np.pi * sol / 669.0)
        temp = -45.0 + 12.0 * season + 18.0 * np.sin(np.pi * (lmst - 8.0) / 12.0)
        out.append(
            {
                "sol": int(sol),
                "resolution": res,
                "data_set": data_set,
                "lmst_h": lmst,
                "temperature_c": float(round(temp + rng.normal(0.0, 1.5), 2)),
                "site": int(sol // sols_per_site),
            }
        )
    return out
