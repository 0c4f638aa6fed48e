"""Stereo geometry over camera models: triangulation, the kinematic-vision residual,
epipolar consistency, and orientation angles.

Depends on :mod:`kvres_core.camera` and the foundation.

Modules and their public names (import them from the module):

``epipolar``
    Epipolar consistency over a dataset: how far each stereo detection departs from the others.
    DEFAULT_MIN_PAIRS, DEFAULT_NOISE_PX, DEFAULT_WINDOW, StereoGaps, epipolar_departures,
    field_departures, stereo_gaps
``orientation``
    Orientation geometry: rigid fits, azimuth and elevation, and the orientation residual.
    NormalResidual, OrientationErrors, azimuth_elevation, fit_rigid, normal_residual,
    orientation_errors
``residuals``
    The kinematic-vision residual: where vision sees the fiducial minus where the arm says it
    is.
    DEFAULT_SPEC_MM, KinematicVisionResidual, kinematic_vision_residual, summarize
``stereo``
    Stereo triangulation: image points in two cameras -> 3D points, ray gap, reprojection error.
    ClosestApproach, Triangulation, closest_approach, refine_points, triangulate
"""
