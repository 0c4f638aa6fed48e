"""The HIPS refit step, one definition for ``kvres refit`` and the refit job.

The options are plain tuples and ``Literal`` types, so that the command line's parser and the
API's request body offer the same ones without importing the numerics; :func:`refit_weights`
turns a weights option into the weights W_i and the text the provenance records;
:func:`refit_pair` refits both cameras of a data window with them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal, get_args

from kvres_core.errors import ConfigurationError

if TYPE_CHECKING:
    import numpy as np

    from kvres_core.camera.params import Subset
    from kvres_core.hips import Loss, RefitResult
    from kvres_core.hips.correspondences import Correspondences
    from kvres_core.io.dataset import ModelSet

__all__ = [
    "LOSS_NAMES",
    "SUBSETS",
    "WEIGHTS",
    "RefitLoss",
    "RefitSubset",
    "RefitWeights",
    "refit_pair",
    "refit_weights",
]

#: The free parameters (:class:`kvres_core.camera.CameraParametrisation`'s subsets).
RefitSubset = Literal["pose", "pose+intrinsics", "all"]
#: How the rows are weighted (:func:`refit_weights`).
RefitWeights = Literal["unity", "target", "approach"]
#: The robust losses offered (a part of :data:`kvres_core.hips.LOSSES`).
RefitLoss = Literal["linear", "soft_l1", "huber"]

SUBSETS: tuple[Subset, ...] = get_args(RefitSubset)
WEIGHTS: tuple[str, ...] = get_args(RefitWeights)
LOSS_NAMES: tuple[str, ...] = get_args(RefitLoss)


def refit_weights(
    data: Correspondences,
    kind: str,
    *,
    target_m: Sequence[float] | None = None,
    radius_m: float = 0.1,
    growth: float = 1.5,
) -> tuple[np.ndarray | None, str]:
    """The weights W_i of a refit by name, and their description for the provenance.

    ``unity``: None (all 1). ``target``: :func:`~kvres_core.hips.target_weights` around
    ``target_m`` (rover frame, metres; required). ``approach``: on-line HIPS,
    :func:`~kvres_core.hips.approach_weights` along the rows in order of sol, so the latest
    images count most.
    """
    import numpy as np  # here, so that the parser's import of this module stays light

    from kvres_core.hips import approach_weights, target_weights

    if kind == "unity":
        return None, "unity"
    if kind == "target":
        if target_m is None:
            raise ConfigurationError("--weights target needs --target X,Y,Z (metres, rover frame)")
        target = [float(x) for x in target_m]
        w = target_weights(data.points_in_rover, target, radius_m=radius_m)
        where = ", ".join(f"{x:.3f}" for x in target)
        return w, f"target [{where}] m, radius {radius_m:g} m"
    if kind == "approach":
        order = np.argsort(data.sol, kind="stable")
        step = np.empty(len(data))
        step[order] = np.arange(len(data))
        return approach_weights(step, growth=growth), f"approach, growth {growth:g} per image"
    raise ConfigurationError(f"weights must be one of {', '.join(WEIGHTS)}, got {kind!r}")


def refit_pair(
    data: Correspondences,
    start: ModelSet,
    *,
    subset: Subset,
    weights: str,
    loss: Loss,
    name: str,
    provenance: Mapping[str, Any],
    spec_mm: float,
    target_m: Sequence[float] | None = None,
) -> tuple[RefitResult, str]:
    """Refit both cameras of ``start`` on ``data`` (:func:`kvres_core.hips.refit_camera_models`)
    with the weights named ``weights``; returns the result and the weights' description."""
    from kvres_core.hips import refit_camera_models

    w, described = refit_weights(data, weights, target_m=target_m)
    result = refit_camera_models(
        data,
        start,
        subset=subset,
        weights=w,
        weights_description=described,
        loss=loss,
        name=name,
        provenance=dict(provenance),
        spec_mm=spec_mm,
    )
    return result, described
