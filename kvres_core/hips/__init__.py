"""Static HIPS: refit a stereo pair's camera models to curated arm/image correspondences.

Hybrid Image-Plane/Stereo (HIPS) makes the cameras agree with the arm: each camera's model
is refitted so that the fiducial centres the arm model places (the kinematic points P_i)
project onto where the fiducial was detected, minimising (HIPS paper, eq. 1)

    J = sum_i W_i [(u_i - f_x(P_i))^2 + (v_i - f_y(P_i))^2]                            (1)

over the free parameters of the model (:class:`~kvres_core.camera.CameraParametrisation`:
``"pose"``, ``"pose+intrinsics"`` or ``"all"``), separately for the left and right camera.
Half-resolution detections are fitted through the full-resolution model mapped by
x_half = (x_full - 0.5) / 2 (:func:`~kvres_core.camera.half_resolution`), so one model serves
both resolutions.

The Jacobian of (1) is analytic for the pose, chained from the model's point Jacobian (a
camera moved by dC sees P - dC; turned by d(phi) about C it sees P + (P - C) x d(phi)), and
for the intrinsics (they move only H and V, on which x and y depend linearly); forward
differences of the projection give the columns of O, R and E. The weights W_i are unity,
an emphasis on a work volume around a target (:func:`target_weights`), or growing along an
approach for on-line HIPS (:func:`approach_weights`). Standard errors and the correlation
matrix come from the Jacobian at the solution; a parameter the data do not constrain (a
near-null direction of the column-scaled Jacobian) is named in a warning.

:func:`refit_camera_models` returns a :class:`RefitResult` (``ok``/``reason``, the new
:class:`~kvres_core.io.dataset.ModelSet` at full and half resolution, provenance, per-camera
fits) and :func:`save_model_set` writes it as JPL text files. :func:`designate_target` is how
HIPS commands the arm: a pixel in each image, through a model set, gives the 3D target.
:func:`held_out_refit` refits on the earlier part of a mission and judges on the later part
(the ``refit`` section of ``kvres run``'s report).

References
----------
Robinson, Baumgartner, Nickels, Litwin, "Hybrid image plane/stereo (HIPS) manipulation for
robotic space applications", Autonomous Robots 23 (2007), eq. (1).
"""

from __future__ import annotations

from kvres_core.hips.fit import LOSSES, CameraFit, Jacobian, Loss, fit_camera
from kvres_core.hips.held_out import HeldOutRefit, held_out_refit, mission_refit
from kvres_core.hips.pair import (
    RefitResult,
    designate_target,
    refit_camera_models,
    save_model_set,
)
from kvres_core.hips.weights import approach_weights, target_weights

__all__ = [
    "LOSSES",
    "CameraFit",
    "HeldOutRefit",
    "Jacobian",
    "Loss",
    "RefitResult",
    "approach_weights",
    "designate_target",
    "fit_camera",
    "held_out_refit",
    "mission_refit",
    "refit_camera_models",
    "save_model_set",
    "target_weights",
]
