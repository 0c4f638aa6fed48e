"""Generate a simulated dataset (format v1) with its ground truth.

>>> result = simulate("mission", seed=1, out_dir="out/demo", n_poses=8)   # doctest: +SKIP

writes ``out/demo/`` (dataset.json, arm.json, cameras/atlo, poses.csv, images/) and
``truth.json``: the effects, the true world (arm, cameras, fiducials) of each pose and, for
every pose, camera and fiducial, the true image position of the fiducial centre (the
projection of its true 3D centre through the true camera model at the image's resolution),
that 3D position, whether the camera sees it and the nuisances in play. The same seed gives
the same bytes.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from kvres_core._types import FloatArray
from kvres_core.arm.kinematics import arm_to_dict
from kvres_core.camera import CameraModel, half_resolution
from kvres_core.detection.fiducials import fiducial_to_json
from kvres_core.errors import ConfigurationError, DatasetError
from kvres_core.io.dataset import DatasetMeta, ModelSet, Pose, write_dataset
from kvres_core.sim.background import Site
from kvres_core.sim.effects import Effect, effect_to_dict, parse_effect
from kvres_core.sim.imaging import Exposure, Sensor, blur, downsample_2x2, expose, quantise
from kvres_core.sim.pose_scene import PlateLook, build_scene, fiducial_truth
from kvres_core.sim.poses import lab_poses, sample_poses
from kvres_core.sim.render import Renderer
from kvres_core.sim.scenario import NuisanceRates, draw_look, mission_schedule, sun_direction
from kvres_core.sim.scene import Lighting
from kvres_core.sim.world import Rig, TrueWorld, lab_rig, mer_rig, true_world

__all__ = ["SimulationResult", "landing_shift", "model_to_dict", "simulate", "write_frame"]

Progress = Callable[[int, int], None]

_TERRAINS = 3  # distinct terrain textures per mission


@dataclass(frozen=True)
class SimulationResult:
    """What :func:`simulate` wrote: the folder, its size and the time spent."""

    path: Path
    n_poses: int
    effects: tuple[Effect, ...]
    render_seconds: float
    total_seconds: float


def landing_shift(rig_name: str) -> Effect:
    """The post-landing shift of the right hazcam that the ``atlo`` models do not know."""
    value = (0.0007, -0.0021, 0.0012) if rig_name == "merb" else (-0.0011, 0.0017, 0.0008)
    return Effect("camera_rotation", (("camera", "right"),), value)


def model_to_dict(model: CameraModel) -> dict[str, Any]:
    """A camera model as JSON: its class, vectors, type and size."""
    out: dict[str, Any] = {"class": type(model).__name__}
    for name in model.vector_fields:
        out[name] = [float(x) for x in getattr(model, name)]
    for name in ("mtype", "mparm"):
        if hasattr(model, name):
            out[name] = getattr(model, name)
    out["xdim"], out["ydim"] = model.xdim, model.ydim
    return out


def write_frame(path: str | Path, image: npt.NDArray[np.uint8] | npt.NDArray[np.uint16]) -> Path:
    """Write a rendered frame as a grayscale PNG, quickly; returns the path.

    The Sub filter and Huffman-only coding: on noisy 12-bit frames about 1.8 times faster to
    encode than zlib level 1 with adaptive filters, for a similar size. The bytes depend only
    on the pixels. Read back with :func:`kvres_core.io.dataset.read_image`.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    ok, encoded = cv2.imencode(
        ".png",
        np.ascontiguousarray(image),
        [
            cv2.IMWRITE_PNG_COMPRESSION,
            1,
            cv2.IMWRITE_PNG_STRATEGY,
            cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
            cv2.IMWRITE_PNG_FILTER,
            cv2.IMWRITE_PNG_FILTER_SUB,
        ],
    )
    if not ok:
        raise DatasetError(f"{p}: cannot encode the image as PNG")
    p.write_bytes(encoded.tobytes())
    return p


def _world_to_dict(world: TrueWorld) -> dict[str, Any]:
    return {
        "arm": arm_to_dict(world.arm),
        "left": model_to_dict(world.left),
        "right": model_to_dict(world.right),
        "fiducials": [fiducial_to_json(f) for f in world.fiducials],
    }


def _render_image(
    renderer: Renderer,
    model: CameraModel,
    site: Site,
    scene: Any,
    light: Lighting,
    exposure: Exposure,
    sensor: Sensor,
    rng: np.random.Generator,
    resolution: str,
    bit_depth: int,
) -> np.ndarray[Any, Any]:
    prims, plates = scene
    radiance = renderer.render(model, site, prims, plates, light)
    dn = expose(
        blur(radiance, sensor.blur_sigma_px if exposure.noise else 0.0), exposure, sensor, rng
    )
    if resolution == "half":
        dn = downsample_2x2(dn)
    return quantise(dn, sensor, bit_depth=bit_depth)


def _pose_factors(plan: dict[str, Any], joint_angles: Any) -> dict[str, float]:
    """The numeric factors of a planned pose, as poses.csv will hold them (driven effects)."""
    roll, pitch = plan["attitude"]
    out = {
        "temperature_c": float(plan["temperature_c"]),
        "lmst_h": round(float(plan["lmst_h"]), 4),
        "roll_rad": float(roll),
        "pitch_rad": float(pitch),
    }
    out.update({f"joint{j + 1}": float(q) for j, q in enumerate(joint_angles)})
    return out


def simulate(
    scenario: str = "mission",
    *,
    seed: int,
    out_dir: str | Path,
    n_poses: int | None = None,
    effects: Sequence[Effect | str] = (),
    resolution: str = "mixed",
    rig: str | None = None,
    with_landing_shift: bool = True,
    nuisances: NuisanceRates | None = None,
    noise: bool = True,
    bit_depth: int = 16,
    sensor: Sensor | None = None,
    progress: Progress | None = None,
) -> SimulationResult:
    """Render a simulated mission or lab session into a v1 dataset folder with truth.json.

    Parameters
    ----------
    scenario : {"mission", "lab"}
    seed : int
        Everything random derives from it: the same seed gives the same bytes.
    out_dir : path-like
        Dataset folder (created).
    n_poses : int, optional
        Mission: number of poses (default 240). Lab: number of arm positions times the 9
        orientations (default 69 x 9 = 621); given, it is rounded up to a multiple of 9.
    effects : sequence of Effect or str
        Injected effects (strings as for :func:`~kvres_core.sim.effects.parse_effect`).
    resolution : {"mixed", "full", "half"}
        Mission only: "mixed" is half resolution before sol 160, full after. The lab is full.
    rig : str, optional
        ``mera`` or ``merb`` (default) for a mission; the lab has its own rig.
    with_landing_shift : bool
        Mission only: add the post-landing camera shift (:func:`landing_shift`) to the effects.
    nuisances : NuisanceRates, optional
        Frequencies of the nuisances (defaults of :class:`NuisanceRates`).
    noise : bool
        False renders noise-free, unblurred images (for tests of the geometry).
    bit_depth : {16, 8}
    sensor : Sensor, optional
        Detector and converter (defaults of :class:`~kvres_core.sim.imaging.Sensor`).
    progress : callable(done, total), optional
        Called after each pose.

    Returns
    -------
    SimulationResult
    """
    start = time.perf_counter()
    sensor = sensor if sensor is not None else Sensor()
    _check_arguments(scenario, bit_depth, n_poses)
    parsed = tuple(parse_effect(e) if isinstance(e, str) else e for e in effects)
    rates = nuisances if nuisances is not None else NuisanceRates()
    streams = np.random.SeedSequence(seed).spawn(4)
    pose_rng, plan_rng, look_rng = (np.random.default_rng(s) for s in streams[:3])
    the_rig, parsed = _rig_and_effects(scenario, rig, with_landing_shift, parsed)
    true_world(the_rig, parsed, 0)  # validates joints and fiducial names before any work

    plans, joint_angles, kinds = _plan(
        scenario, the_rig, n_poses, resolution, rates, pose_rng, plan_rng, seed
    )
    out = Path(out_dir)
    renderer = Renderer(the_rig)
    noise_seeds = streams[3].spawn(len(plans))
    worlds: list[dict[str, Any]] = []
    world_index: dict[str, int] = {}
    poses: list[Pose] = []
    truth_poses: list[dict[str, Any]] = []
    render_seconds = 0.0
    for k, plan in enumerate(plans):
        world = true_world(the_rig, parsed, plan["sol"], _pose_factors(plan, joint_angles[k]))
        look, exposures, names = draw_look(rates, look_rng, the_rig.plate_radius_m, noise)
        if not noise:
            look, exposures, names = PlateLook(), (Exposure(noise=False),) * 2, ()
        names = (*names, kinds[k]) if kinds[k] != "placement" else names
        light = Lighting(sun=sun_direction(plan["lmst_h"]))
        scene = build_scene(
            the_rig, world, joint_angles[k], attitude_rad=plan["attitude"], look=look
        )
        t0 = time.perf_counter()
        rng = np.random.default_rng(noise_seeds[k])
        files, cams = _render_cameras(
            renderer, world, scene, light, exposures, plan, sensor, rng, bit_depth, out
        )
        render_seconds += time.perf_counter() - t0
        key = repr(sorted(_world_to_dict(world).items()))
        if key not in world_index:
            world_index[key] = len(worlds)
            worlds.append(_world_to_dict(world))
        poses.append(_dataset_pose(plan, joint_angles[k], files, scenario))
        truth_poses.append(
            {
                "pose_id": plan["pose_id"],
                "sol": plan["sol"],
                "resolution": plan["resolution"],
                "kind": kinds[k],
                "world": world_index[key],
                "nuisances": list(names),
                "cameras": cams,
            }
        )
        if progress is not None:
            progress(k + 1, len(plans))

    truth = {
        "format": "kvres-truth",
        "version": 1,
        "scenario": scenario,
        "seed": seed,
        "rig": the_rig.name,
        "effects": [effect_to_dict(e) for e in parsed],
        "nominal": _world_to_dict(true_world(the_rig, (), 0)),
        "worlds": worlds,
        "poses": truth_poses,
    }
    _write(out, the_rig, scenario, seed, poses, truth)
    return SimulationResult(out, len(plans), parsed, render_seconds, time.perf_counter() - start)


def _rig_and_effects(
    scenario: str, rig: str | None, with_landing_shift: bool, effects: tuple[Effect, ...]
) -> tuple[Rig, tuple[Effect, ...]]:
    """The rig of the scenario, and the effects with the landing shift first on a mission."""
    if scenario == "mission":
        the_rig = mer_rig(rig or "merb")
        if with_landing_shift:
            effects = (landing_shift(the_rig.name), *effects)
        return the_rig, effects
    return lab_rig(), effects


def _check_arguments(scenario: str, bit_depth: int, n_poses: int | None) -> None:
    if scenario not in ("mission", "lab"):
        raise ConfigurationError(f"scenario is {scenario!r}, expected mission or lab")
    if bit_depth not in (8, 16):
        raise ConfigurationError(f"bit_depth is {bit_depth!r}, expected 8 or 16")
    if n_poses is not None and n_poses < 1:
        raise ConfigurationError(f"n_poses is {n_poses!r}, expected a positive number")


def _render_cameras(
    renderer: Renderer,
    world: TrueWorld,
    scene: Any,
    light: Lighting,
    exposures: Sequence[Exposure],
    plan: Mapping[str, Any],
    sensor: Sensor,
    rng: np.random.Generator,
    bit_depth: int,
    out: Path,
) -> tuple[dict[str, Path], dict[str, Any]]:
    """Render and write both images of one pose; their files and the cameras' truth."""
    site: Site = plan["site"]
    files = {}
    cams: dict[str, Any] = {}
    for side, model, exposure in (
        ("left", world.left, exposures[0]),
        ("right", world.right, exposures[1]),
    ):
        image = _render_image(
            renderer,
            model,
            site,
            scene,
            light,
            exposure,
            sensor,
            rng,
            plan["resolution"],
            bit_depth,
        )
        path = out / "images" / f"{plan['pose_id']}_{side[0].upper()}.png"
        write_frame(path, image)
        files[side] = path
        entries = _fiducials_truth(renderer, model, scene, plan["resolution"])
        cams[side] = {"exposure": exposure.scale, "haze": exposure.haze, "fiducials": entries}
    return files, cams


def _fiducials_truth(
    renderer: Renderer, model: CameraModel, scene: Any, resolution: str
) -> list[dict[str, Any]]:
    """What each plate of the scene truly is in one camera: its pixel, pose and visibility."""
    model_at_res = half_resolution(model) if resolution == "half" else model
    entries = []
    for plate in scene[1]:
        ft = fiducial_truth(model, plate, scene[0], occluders=renderer.rover_parts)
        uv = None
        if ft.uv is not None:
            uv_arr, _ = model_at_res.project(plate.centre)
            uv = [float(uv_arr[0]), float(uv_arr[1])]
        entries.append(
            {
                "fiducial": ft.name,
                "sample_line": uv,
                "xyz_m": list(ft.xyz_m),
                "normal": list(ft.normal),
                "visible": ft.visible,
                "in_image": ft.in_image,
                "facing": bool(ft.facing),
                "occluded": ft.occluded,
                "view_angle_deg": ft.view_angle_deg,
            }
        )
    return entries


def _dataset_pose(
    plan: Mapping[str, Any], joint_angles: FloatArray, files: Mapping[str, Path], scenario: str
) -> Pose:
    roll, pitch = plan["attitude"]
    return Pose(
        pose_id=plan["pose_id"],
        sol=plan["sol"],
        resolution=plan["resolution"],
        joint_angles=joint_angles,
        left_image=files["left"],
        right_image=files["right"],
        lmst_h=round(plan["lmst_h"], 4),
        data_set=plan["data_set"],
        temperature_c=plan["temperature_c"],
        roll_rad=roll,
        pitch_rad=pitch,
        instrument="MB" if scenario == "mission" else None,
    )


def _write(
    out: Path,
    the_rig: Rig,
    scenario: str,
    seed: int,
    poses: Sequence[Pose],
    truth: Mapping[str, Any],
) -> None:
    """Write the dataset folder with its truth."""
    meta = DatasetMeta(
        name=f"{the_rig.name}-{scenario}-seed{seed}",
        rig=the_rig.name,
        description=(
            f"simulated {scenario}, seed {seed}, {len(poses)} poses; ground truth in truth.json"
        ),
        image_size=(the_rig.left.xdim, the_rig.left.ydim),
    )
    write_dataset(
        out,
        meta=meta,
        fiducials=the_rig.fiducials,
        arm=the_rig.arm,
        model_sets=[ModelSet("atlo", the_rig.left, the_rig.right)],
        poses=poses,
        truth=truth,
    )


def _plan(
    scenario: str,
    rig: Rig,
    n_poses: int | None,
    resolution: str,
    rates: NuisanceRates,
    pose_rng: np.random.Generator,
    plan_rng: np.random.Generator,
    seed: int,
) -> tuple[list[dict[str, Any]], np.ndarray[Any, Any], list[str]]:
    if scenario == "mission":
        n = 240 if n_poses is None else n_poses
        n_out = round(rates.out_of_view * n)
        n_edge = round(rates.edge_on * n)
        sample = sample_poses(
            rig,
            {"placement": n - n_out - n_edge, "edge_on": n_edge, "out_of_view": n_out},
            pose_rng,
        )
        schedule = mission_schedule(n, plan_rng, resolution=resolution)
        sites: dict[int, tuple[Site, tuple[float, float]]] = {}
        plans = []
        for k, item in enumerate(schedule):
            idx = int(item["site"])  # type: ignore[call-overload]
            if idx not in sites:
                # a few terrains, revisited: each costs a background render per camera
                terrain = idx % min(_TERRAINS, 1 + n // 40)
                att = plan_rng.normal(0.0, 0.04, 2)
                sites[idx] = (
                    Site(seed=seed * 1000 + terrain, rocks=0.4 + 0.5 * terrain),
                    (float(att[0]), float(att[1])),
                )
            site, att_rad = sites[idx]
            plans.append({**item, "pose_id": f"p{k:04d}", "site": site, "attitude": att_rad})
        return plans, sample.joint_angles, list(sample.kinds)
    n_positions = 69 if n_poses is None else max(1, -(-n_poses // 9))
    q, labels = lab_poses(rig, pose_rng, n_positions=n_positions)
    site = Site(seed=seed, style="lab", ground_z_m=0.35)
    plans = []
    for k, (pos, az, el) in enumerate(labels):
        plans.append(
            {
                "pose_id": f"l{pos:03d}_{k % 9}",
                "sol": 0,
                "resolution": "full",
                "data_set": "lab",
                "lmst_h": 12.0 + 0.01 * k,
                "temperature_c": 21.0,
                "site": site,
                "attitude": (0.0, 0.0),
                "az": az,
                "el": el,
            }
        )
    return plans, q, ["placement"] * len(plans)
