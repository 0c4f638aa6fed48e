"""Curated 5D data as flat arrays, and how to split it for held-out judgement.

The HIPS refit and the comparison of model sets (KVRes section 4) both work on *curated
correspondences*: for each accepted detection, the fiducial centre placed by the arm model
(the kinematic point, rover frame) and its image position in the left and right image. A
:class:`Correspondences` holds them, one row per (pose, fiducial). Held-out judgement uses a
:func:`time_split` (train up to sol X, test after) or a :func:`random_split` by pose.

>>> import numpy as np
>>> data = Correspondences(
...     pose_id=["a", "b", "c"], fiducial=["mbcp"] * 3, sol=[1, 5, 9],
...     resolution=["half", "full", "full"], points_in_rover=np.zeros((3, 3)),
...     uv_left=np.zeros((3, 2)), uv_right=np.zeros((3, 2)))
>>> split = time_split(data, sol_max=5)
>>> split.train.tolist(), split.test.tolist()
([True, True, False], [False, False, True])
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from kvres_core._checks import as_float_array
from kvres_core._types import BoolArray, FloatArray, IntArray
from kvres_core.arm.kinematics import fiducial_in_rover
from kvres_core.io.dataset import Dataset, Measurement

if TYPE_CHECKING:
    from kvres_core.pipeline import PoseResult

__all__ = [
    "RESOLUTIONS",
    "Correspondences",
    "Split",
    "correspondences_from_dataset",
    "correspondences_from_results",
    "default_sol_max",
    "pose_sols",
    "random_split",
    "time_split",
]

StrArray = npt.NDArray[np.str_]

RESOLUTIONS = ("full", "half")


def _frozen(array: npt.NDArray[Any]) -> npt.NDArray[Any]:
    out = np.array(array, copy=True)
    out.setflags(write=False)
    return out


def _text_column(value: npt.ArrayLike | None, n: int, name: str, default: str) -> StrArray:
    if value is None or isinstance(value, str):
        text = default if value is None else value
        return np.asarray([text] * n, dtype=np.str_)
    out = np.asarray(value, dtype=np.str_)
    if out.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {out.shape}")
    return out


@dataclass(frozen=True, eq=False, init=False)
class Correspondences:
    """Curated correspondences: kinematic 3D points and their image positions, one row each.

    Parameters
    ----------
    pose_id, fiducial : (N,) array_like of str
        The pose and the fiducial of each row.
    sol : (N,) array_like of int
    resolution : (N,) array_like of ``"full"`` / ``"half"``, or one str for every row
        The resolution of the row's images; ``uv_left`` / ``uv_right`` are in its pixels.
    points_in_rover : (N, 3) array_like
        Fiducial centres placed by the arm model (forward kinematics), rover frame, metres.
    uv_left, uv_right : (N, 2) array_like
        (sample, line) of the detected fiducial centre in each image; NaN where the
        detection in that image was not accepted.
    data_set : (N,) array_like of str, or one str, optional
        Data-set tag of each row (``""`` when none).

    All arrays are copied read-only.
    """

    pose_id: StrArray
    fiducial: StrArray
    sol: IntArray
    resolution: StrArray
    points_in_rover: FloatArray
    uv_left: FloatArray
    uv_right: FloatArray
    data_set: StrArray

    def __init__(
        self,
        *,
        pose_id: npt.ArrayLike,
        fiducial: npt.ArrayLike,
        sol: npt.ArrayLike,
        resolution: npt.ArrayLike,
        points_in_rover: npt.ArrayLike,
        uv_left: npt.ArrayLike,
        uv_right: npt.ArrayLike,
        data_set: npt.ArrayLike | None = None,
    ) -> None:
        points = as_float_array(points_in_rover, ("N", 3), name="points_in_rover")
        n = points.shape[0]
        q_l = as_float_array(uv_left, (n, 2), name="uv_left", finite=False)
        q_r = as_float_array(uv_right, (n, 2), name="uv_right", finite=False)
        sols = np.asarray(sol)
        if sols.shape != (n,) or (sols.size and not np.issubdtype(sols.dtype, np.integer)):
            raise ValueError(f"sol must be ({n},) integers, got {sols.dtype} {sols.shape}")
        res = _text_column(resolution, n, "resolution", "full")
        bad = ~np.isin(res, RESOLUTIONS)
        if np.any(bad):
            raise ValueError(f"resolution must be 'full' or 'half', got {str(res[bad][0])!r}")
        columns: dict[str, npt.NDArray[Any]] = {
            "pose_id": _text_column(pose_id, n, "pose_id", ""),
            "fiducial": _text_column(fiducial, n, "fiducial", ""),
            "sol": sols.astype(np.int64),
            "resolution": res,
            "points_in_rover": points,
            "uv_left": q_l,
            "uv_right": q_r,
            "data_set": _text_column(data_set, n, "data_set", ""),
        }
        for key, value in columns.items():
            object.__setattr__(self, key, _frozen(value))

    def __len__(self) -> int:
        return int(self.points_in_rover.shape[0])

    def select(self, rows: npt.ArrayLike) -> Correspondences:
        """The rows picked by a boolean mask (N,) or an index array."""
        pick = np.asarray(rows)
        if pick.dtype == np.bool_ and pick.shape != (len(self),):
            raise ValueError(f"rows must be a mask of shape ({len(self)},), got {pick.shape}")
        return Correspondences(
            pose_id=self.pose_id[pick],
            fiducial=self.fiducial[pick],
            sol=self.sol[pick],
            resolution=self.resolution[pick],
            points_in_rover=self.points_in_rover[pick],
            uv_left=self.uv_left[pick],
            uv_right=self.uv_right[pick],
            data_set=self.data_set[pick],
        )

    @property
    def poses(self) -> StrArray:
        """The distinct pose ids, in order of first appearance."""
        _, first = np.unique(self.pose_id, return_index=True)
        return self.pose_id[np.sort(first)]

    @property
    def stereo(self) -> BoolArray:
        """Rows measured in both images (the ones a triangulation can use), (N,)."""
        return np.asarray(
            np.all(np.isfinite(self.uv_left), axis=1) & np.all(np.isfinite(self.uv_right), axis=1)
        )


def correspondences_from_dataset(
    dataset: Dataset,
    measurements: Iterable[Measurement] | None = None,
    *,
    deflection: bool = True,
) -> Correspondences:
    """The correspondences of a dataset's measurements, with kinematic points from its arm.

    Parameters
    ----------
    dataset : Dataset
        Supplies the poses (joint angles, sol, resolution, attitude), the arm model and the
        fiducials.
    measurements : iterable of Measurement, optional
        Accepted detections (``dataset.measurements`` by default, which in a cleaned export
        are exactly the accepted ones). Measurements of unknown poses or fiducials raise.
    deflection : bool
        Include the arm model's gravity deflection in the kinematic points.

    Returns
    -------
    Correspondences
        One row per (pose, fiducial) measured in at least one image, in pose order.
    """
    found = list(dataset.measurements if measurements is None else measurements)
    poses = {pose.pose_id: k for k, pose in enumerate(dataset.poses)}
    names = {f.name for f in dataset.fiducials}
    uv: dict[tuple[int, str], dict[str, tuple[float, float]]] = {}
    for m in found:
        if m.pose_id not in poses:
            raise ValueError(f"measurement of pose {m.pose_id!r}, which the dataset lacks")
        if m.fiducial not in names:
            raise ValueError(f"measurement of fiducial {m.fiducial!r}, which the dataset lacks")
        uv.setdefault((poses[m.pose_id], m.fiducial), {})[m.camera] = (m.sample, m.line)
    keys = sorted(uv, key=lambda key: (key[0], key[1]))
    n = len(keys)
    points = np.zeros((n, 3))
    for fid in dataset.fiducials:
        rows = [i for i, key in enumerate(keys) if key[1] == fid.name]
        if not rows:
            continue
        chosen = [dataset.poses[keys[i][0]] for i in rows]
        angles = np.stack([p.joint_angles for p in chosen])
        attitude = np.array([[p.roll_rad or 0.0, p.pitch_rad or 0.0] for p in chosen])
        xyz, _ = fiducial_in_rover(
            dataset.arm,
            angles,
            fid.xyz_m,
            fid.normal,
            attitude_rad=attitude,
            deflection=deflection,
        )
        points[rows] = xyz
    nan2 = (float("nan"), float("nan"))
    pose_of = [dataset.poses[key[0]] for key in keys]
    return Correspondences(
        pose_id=[p.pose_id for p in pose_of],
        fiducial=[key[1] for key in keys],
        sol=np.array([p.sol for p in pose_of], dtype=np.int64),
        resolution=[p.resolution for p in pose_of] if n else np.zeros(0, dtype=np.str_),
        points_in_rover=points,
        uv_left=np.array([uv[key].get("left", nan2) for key in keys]).reshape(n, 2),
        uv_right=np.array([uv[key].get("right", nan2) for key in keys]).reshape(n, 2),
        data_set=[p.data_set or "" for p in pose_of],
    )


def correspondences_from_results(
    results: Iterable[PoseResult],
    dataset: Dataset | None = None,
) -> Correspondences:
    """The correspondences of a pipeline run: its accepted detections, one row each.

    Parameters
    ----------
    results : iterable of PoseResult
        :func:`kvres_core.pipeline.process_dataset`'s results with one model set. Only the
        fiducials found in both images and accepted (``FiducialResult.accepted``) give rows;
        their kinematic points are the ones the pipeline placed (arm model with deflection
        and the pose's attitude), their image positions the detected (or measured) ones.
    dataset : Dataset, optional
        Supplies the poses' data-set tags (``""`` without it).

    Returns
    -------
    Correspondences
        In the order of ``results`` and, within a pose, of its fiducials.
    """
    tags = {} if dataset is None else {p.pose_id: p.data_set or "" for p in dataset.poses}
    rows = [(r, f) for r in results for f in r.fiducials if f.accepted]
    n = len(rows)
    return Correspondences(
        pose_id=np.asarray([r.pose_id for r, _ in rows], dtype=np.str_),
        fiducial=np.asarray([f.fiducial for _, f in rows], dtype=np.str_),
        sol=np.array([r.sol for r, _ in rows], dtype=np.int64),
        resolution=np.asarray([r.resolution for r, _ in rows], dtype=np.str_),
        points_in_rover=np.array([f.kinematic_in_rover for _, f in rows]).reshape(n, 3),
        uv_left=np.array([f.left.detected_uv for _, f in rows]).reshape(n, 2),
        uv_right=np.array([f.right.detected_uv for _, f in rows]).reshape(n, 2),
        data_set=np.asarray([tags.get(r.pose_id, "") for r, _ in rows], dtype=np.str_),
    )


# --- evaluation -----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Split:
    """Training and test rows (boolean masks of shape (N,)) and how they were chosen."""

    train: BoolArray
    test: BoolArray
    description: dict[str, Any]

    @property
    def n_train_poses(self) -> int:
        return int(self.description.get("train_poses", 0))

    @property
    def n_test_poses(self) -> int:
        return int(self.description.get("test_poses", 0))


def pose_sols(data: Correspondences) -> IntArray:
    _, first = np.unique(data.pose_id, return_index=True)
    return data.sol[np.sort(first)]


def _count_poses(data: Correspondences, mask: BoolArray) -> int:
    return int(np.unique(data.pose_id[mask]).size)


def default_sol_max(data: Correspondences, fraction: float = 0.6) -> int:
    """The sol at or below which ``fraction`` of the poses lie (the spec's ``train.sol_max``)."""
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"fraction must be in (0, 1), got {fraction!r}")
    if len(data) == 0:
        raise ValueError("data has no rows, so it has no sols")
    return int(np.quantile(pose_sols(data), fraction, method="inverted_cdf"))


def time_split(data: Correspondences, sol_max: int) -> Split:
    """Train on rows up to ``sol_max`` (inclusive), test on the later ones."""
    train = data.sol <= sol_max
    test = ~train
    return Split(
        train,
        test,
        {
            "kind": "time",
            "sol_max": int(sol_max),
            "train_poses": _count_poses(data, train),
            "test_poses": _count_poses(data, test),
        },
    )


def random_split(
    data: Correspondences,
    *,
    seed: int | np.random.Generator,
    n_train: int | None = None,
    train_fraction: float = 0.5,
) -> Split:
    """A random split by pose: all rows of a pose fall on the same side.

    ``n_train`` poses are drawn for training (else ``round(train_fraction * poses)``); the
    rest are the test poses. The HIPS paper's Table I used about 213 training and 243 test
    poses.
    """
    rng = np.random.default_rng(seed)
    poses = data.poses
    if n_train is None:
        if not 0.0 < train_fraction < 1.0:
            raise ValueError(f"train_fraction must be in (0, 1), got {train_fraction!r}")
        n_train = round(train_fraction * poses.size)
    if not 0 <= n_train <= poses.size:
        raise ValueError(f"n_train must be 0..{poses.size} (the poses), got {n_train!r}")
    chosen = rng.choice(poses.size, size=n_train, replace=False)
    train = np.isin(data.pose_id, poses[chosen])
    return Split(
        train,
        ~train,
        {
            "kind": "random",
            "train_poses": int(n_train),
            "test_poses": int(poses.size - n_train),
        },
    )
