"""Synthetic measurements with hidden causes, for the diagnosis tests and benchmark.

Poses are MER-1 IDD placements that put the Moessbauer plate in view of both front hazcams
(the simulator's ``merb`` rig and pose sampler); the truth at each sol is the simulator's
``true_world`` under the hidden effects, and the measured image positions are the projection
of the true plate centre through the true cameras plus Gaussian noise.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kvres_core.causes import (
    Cause,
    Measurements,
    World,
    predict,
    predict_changed,
    world_from_models,
)
from kvres_core.sim import Effect, effect_value, mer_rig, parse_effect, true_world
from kvres_core.sim.poses import sample_poses
from kvres_core.sim.world import Rig


@functools.cache
def _rig() -> Rig:
    return mer_rig("merb")


@functools.cache
def _placements(n: int, seed: int) -> np.ndarray:
    sample = sample_poses(_rig(), {"placement": n}, np.random.default_rng(seed), batch=4000)
    q = sample.joint_angles
    q.setflags(write=False)
    return q


@dataclass(frozen=True, eq=False)
class Scene:
    measurements: Measurements
    nominal: World
    effects: tuple[Effect, ...]


def nominal_world() -> World:
    rig = _rig()
    return world_from_models(rig.arm, rig.fiducials, left=rig.left, right=rig.right)


def make_scene(
    effects: Sequence[str | Effect] = (),
    *,
    seed: int,
    n_poses: int = 200,
    noise_px: float = 0.2,
    sol_max: int = 900,
    pose_seed: int | None = None,
    half_before_sol: int | None = None,
    attitude_rad: float = 0.08,
    climate: str = "random",
) -> Scene:
    """Measurements of ``n_poses`` placements at random sols 0..sol_max under ``effects``.

    ``climate`` says how local time and temperature go: ``"random"`` (independent draws),
    ``"mission"`` (the simulated mission's law: a seasonal swing and the time of day) or
    ``"diurnal"`` (temperature follows the time of day alone: the two cannot be told apart).
    """
    rig = _rig()
    rng = np.random.default_rng(seed)
    q = _placements(n_poses, seed if pose_seed is None else pose_seed)
    sols = np.sort(rng.integers(0, sol_max + 1, n_poses)).astype(float)
    attitude = rng.uniform(-attitude_rad, attitude_rad, size=(n_poses, 2))
    half = np.zeros(n_poses, dtype=bool) if half_before_sol is None else sols < half_before_sol
    parsed = tuple(parse_effect(e) if isinstance(e, str) else e for e in effects)
    noise = rng.normal(0.0, noise_px, (n_poses, 4))
    lmst = rng.uniform(10.0, 15.0, n_poses)
    temperature = rng.normal(-40.0, 10.0, n_poses)
    if climate != "random":
        daily = 18.0 * np.sin(np.pi * (lmst - 8.0) / 12.0)
        season = 12.0 * np.cos(2.0 * np.pi * sols / 669.0) if climate == "mission" else 0.0
        jitter = (temperature + 40.0) / 10.0 * (1.5 if climate == "mission" else 0.1)
        temperature = -45.0 + season + daily + jitter
    factors = [
        {
            "temperature_c": float(temperature[i]),
            "lmst_h": float(lmst[i]),
            "roll_rad": float(attitude[i, 0]),
            "pitch_rad": float(attitude[i, 1]),
            **{f"joint{j + 1}": float(x) for j, x in enumerate(q[i])},
        }
        for i in range(n_poses)
    ]
    uv = np.empty((n_poses, 4))
    # poses at which every effect has the same value share one true world
    values = np.array(
        [
            np.concatenate([[0.0], *(effect_value(e, s, f) for e in parsed)])
            for s, f in zip(sols, factors, strict=True)
        ]
    )
    _, group = np.unique(values, axis=0, return_inverse=True)
    for g in np.unique(group):
        rows = np.flatnonzero(group.reshape(-1) == g)
        truth = true_world(rig, parsed, float(sols[rows[0]]), factors[rows[0]])
        world = world_from_models(truth.arm, truth.fiducials, left=truth.left, right=truth.right)
        sub = Measurements(
            q[rows],
            sols[rows],
            ("mbcp",) * rows.size,
            uv_left=np.zeros((rows.size, 2)),
            uv_right=np.zeros((rows.size, 2)),
            half=half[rows],
            attitude_rad=attitude[rows],
        )
        uv[rows] = predict(world, sub)
    uv = uv + noise
    meas = Measurements(
        q,
        sols,
        ("mbcp",) * n_poses,
        uv_left=uv[:, :2],
        uv_right=uv[:, 2:],
        half=half,
        attitude_rad=attitude,
        lmst_h=lmst,
        temperature_c=temperature,
        pose_id=tuple(f"p{i:04d}" for i in range(n_poses)),
    )
    return Scene(meas, nominal_world(), parsed)


def effect_strength(world: World, meas: Measurements, effect: Effect) -> float:
    """Sum of squares of the shift (px² or m²) that ``effect`` alone makes in what ``world``
    predicts for ``meas``: the truth's order of strength of several hidden causes."""
    factors = meas.factors()
    value = np.array(
        [
            effect_value(effect, s, {k: v[i] for k, v in factors.items()})
            for i, s in enumerate(meas.sol)
        ]
    )
    shift = predict_changed(world, meas, [(Cause(effect.cause, effect.params), value)])
    return float(np.nansum((shift - predict(world, meas)) ** 2))
