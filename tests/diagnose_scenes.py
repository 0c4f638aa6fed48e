"""Synthetic measurements with hidden causes, for the diagnosis tests and benchmark.

Poses are MER-1 IDD placements that put the Moessbauer plate in view of both front hazcams
(the simulator's ``merb`` rig and pose sampler); the truth at each sol is the simulator's
``true_world`` under the hidden effects, and the measured image positions are the projection
of the true plate centre through the true cameras plus Gaussian noise.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kvres_core.detection.fiducials import plane_basis
from kvres_core.diagnosis.causes import (
    Cause,
    Measurements,
    World,
    predict,
    predict_changed,
    world_from_models,
)
from kvres_core.diagnosis.findings import Finding
from kvres_core.diagnosis.orientation_evidence import predict_normals
from kvres_core.io.dataset import DatasetMeta, Measurement, ModelSet, write_dataset
from kvres_core.io.dataset import Pose as DatasetPose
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
    normal_stderr_deg: float | None = None,
    shared_noise_px: float = 0.0,
) -> Scene:
    """Measurements of ``n_poses`` placements at random sols 0..sol_max under ``effects``.

    With ``normal_stderr_deg`` the measurements carry the plate's measured normal too: the one
    the true world shows through the nominal cameras
    (:func:`~kvres_core.diagnosis.orientation_evidence.predict_normals`) plus Gaussian noise of
    that size per tilt component, with that standard error.

    ``climate`` says how local time and temperature go: ``"random"`` (independent draws),
    ``"mission"`` (the simulated mission's law: a seasonal swing and the time of day) or
    ``"diurnal"`` (temperature follows the time of day alone: the two cannot be told apart).
    ``shared_noise_px`` adds an error shared by the two images of a pair (the same shift in
    both, per coordinate), as a detector's view-dependent errors are: it cancels in the
    epipolar departure.
    """
    rig = _rig()
    rng = np.random.default_rng(seed)
    q = _placements(n_poses, seed if pose_seed is None else pose_seed)
    sols = np.sort(rng.integers(0, sol_max + 1, n_poses)).astype(float)
    attitude = rng.uniform(-attitude_rad, attitude_rad, size=(n_poses, 2))
    half = np.zeros(n_poses, dtype=bool) if half_before_sol is None else sols < half_before_sol
    parsed = tuple(parse_effect(e) if isinstance(e, str) else e for e in effects)
    noise = rng.normal(0.0, noise_px, (n_poses, 4))
    if shared_noise_px > 0.0:
        noise += np.tile(rng.normal(0.0, shared_noise_px, (n_poses, 2)), 2)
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
    normals = np.empty((n_poses, 3))
    faces = {f.name: f.unit_normal for f in rig.fiducials}
    reference = nominal_world()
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
        normals[rows] = predict_normals(world, sub, faces, reference=reference)
    uv = uv + noise
    normal_kw: dict[str, Any] = {}
    if normal_stderr_deg is not None:
        sigma = math.radians(normal_stderr_deg)
        t0, t1 = plane_basis(normals)
        tilt = rng.normal(0.0, sigma, (n_poses, 2))
        noisy = normals + tilt[:, :1] * t0 + tilt[:, 1:] * t1
        normal_kw = {
            "normal_in_rover": noisy / np.linalg.norm(noisy, axis=1, keepdims=True),
            "normal_stderr_rad": np.full(n_poses, sigma),
        }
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
        **normal_kw,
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


#: the driven effects the tests and benchmarks hide, by name: (cause, driver)
DRIVEN_KINDS = {
    "camera_rotation(right)/temperature": ("camera_rotation", "temperature_c"),
    "joint_offset/scale": ("joint_offset", "own joint"),
    "joint_compliance/pitch": ("joint_compliance", "pitch_rad"),
}
#: effects outside every form of the diagnosis
OUTSIDE_KINDS = ("camera_rotation(right)/flip", "joint_offset/periodic")


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return np.asarray(v / np.linalg.norm(v))


def draw_driven(name: str, rng: np.random.Generator, *, pitch_sd_rad: float = 0.05) -> Effect:
    """A random effect that follows a pose factor, at real-rover size.

    ``camera_rotation(right)/temperature``: the right camera turns 0.01-0.02 degrees per
    kelvin about a random axis; ``joint_offset/scale``: a joint's encoder reads 0.2-0.6 % long
    or short (offset = per_unit x its own angle); ``joint_compliance/pitch``: a joint's
    compliance changes by 30-100 % of its nominal value per ``pitch_sd_rad`` of rover pitch.
    """
    cause, driver = DRIVEN_KINDS[name]
    sign = float(rng.choice([-1.0, 1.0]))
    if cause == "camera_rotation":
        rate = tuple(float(x) for x in _unit(rng) * np.radians(rng.uniform(0.01, 0.02)))
        return Effect(cause, (("camera", "right"),), (0.0,) * 3, driver=driver, per_unit=rate,
                      reference=-40.0)  # fmt: skip
    if cause == "joint_offset":
        joint = int(rng.integers(1, 6))
        return Effect(cause, (("joint", joint),), (0.0,), driver=f"joint{joint}",
                      per_unit=(sign * float(rng.uniform(0.002, 0.006)),))  # fmt: skip
    compliance = _rig().arm.compliance_rad_per_nm
    joint = int(rng.choice(np.flatnonzero(compliance > 0.0))) + 1
    rate = sign * float(rng.uniform(0.3, 1.0)) * float(compliance[joint - 1]) / pitch_sd_rad
    return Effect(cause, (("joint", joint),), (0.0,), driver=driver, per_unit=(rate,))


def draw_outside(name: str, rng: np.random.Generator) -> Effect:
    """An effect no form of the diagnosis describes: the right camera jumping back and forth
    between two positions 0.1-0.3 degrees apart every 100-160 sols, or a joint offset of
    2-5 mrad swinging as a sine of period 150-250 sols."""
    if name == "camera_rotation(right)/flip":
        value = tuple(float(x) for x in _unit(rng) * np.radians(rng.uniform(0.05, 0.15)))
        return Effect("camera_rotation", (("camera", "right"),), value,
                      period_sol=float(rng.uniform(100, 160)))  # fmt: skip
    joint = int(rng.integers(1, 6))
    return Effect("joint_offset", (("joint", joint),), (float(rng.uniform(2e-3, 5e-3)),),
                  period_sol=float(rng.uniform(150, 250)), wave="sine")  # fmt: skip


def score_driven(finding: Finding, effect: Effect) -> dict[str, Any]:
    """The checks of a driven effect: the finding (or its confounded group) names the cause
    and its factor; its per-unit rate lies within 3 standard errors and 15 % of the truth (a
    confounded stand-in: 15 %); the gain is positive. With the errors measured."""
    target = Cause(effect.cause, effect.params)
    truth = np.asarray(effect.per_unit, dtype=np.float64)
    out: dict[str, Any] = {
        "named": False,
        "estimate": False,
        "gain": finding.gain > 0.0,
        "z": math.nan,
        "rel": math.nan,
        "gain_value": float(finding.gain),
    }
    if finding.cause == target and finding.driver == effect.driver:
        est, se = finding.per_unit, finding.per_unit_stderr
        out["named"] = True
    else:
        match = [c for c in finding.confounded_with
                 if c.cause == target and c.driver == effect.driver]  # fmt: skip
        if not match:
            return out
        est, se = match[0].per_unit, None
        out["named"] = True
    if est is None:
        return out
    out["rel"] = float(np.linalg.norm(est - truth) / np.linalg.norm(truth))
    if se is not None:
        out["z"] = float(np.max(np.abs(est - truth) / np.maximum(se, 1e-300)))
    out["estimate"] = bool(out["rel"] <= 0.15 and (se is None or out["z"] <= 3.0))
    return out


def write_measured_dataset(
    root: Path,
    effects: Sequence[str | Effect],
    *,
    seed: int,
    n_poses: int = 120,
    climate: str = "random",
    noise_px: float = 0.2,
) -> Path:
    """A v1 folder whose measurements.csv holds the noisy true projections of a scene."""
    scene = make_scene(effects, seed=seed, n_poses=n_poses, pose_seed=0, climate=climate,
                       noise_px=noise_px)  # fmt: skip
    rig = _rig()
    m = scene.measurements
    if m.uv_left is None or m.uv_right is None or m.attitude_rad is None or m.pose_id is None:
        raise ValueError("a scene has image positions, attitudes and pose ids")
    lmst = m.factor("lmst_h")
    temperature = m.factor("temperature_c")
    poses, measurements = [], []
    for i, key in enumerate(m.pose_id):
        poses.append(
            DatasetPose(
                key,
                int(m.sol[i]),
                "full",
                m.joint_angles[i],
                lmst_h=float(lmst[i]),
                temperature_c=float(temperature[i]),
                roll_rad=float(m.attitude_rad[i, 0]),
                pitch_rad=float(m.attitude_rad[i, 1]),
            )
        )
        for camera, uv in (("left", m.uv_left[i]), ("right", m.uv_right[i])):
            measurements.append(Measurement(key, camera, "mbcp", float(uv[0]), float(uv[1])))
    return write_dataset(
        root,
        meta=DatasetMeta(name=root.name, rig="merb"),
        fiducials=rig.fiducials,
        arm=rig.arm,
        model_sets=[ModelSet("atlo", rig.left, rig.right)],
        poses=poses,
        measurements=measurements,
    )
