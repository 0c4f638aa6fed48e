"""Finding a fiducial in an image: fiducial shapes, directed-edge templates, score maps, the
detector, its false-positive metrics, the acceptance rule, baselines, and the plate normal
measured from the rings.

Depends on :mod:`kvres_core.geometry`, :mod:`kvres_core.arm.kinematics`, :mod:`kvres_core.camera`.

Modules and their public names (import them from the module):

``acceptance``
    Automatic acceptance of detections: a threshold rule fitted to a target type I rate.
    BATCH_METRICS, DEFAULT_FIT_METRICS, DEFAULT_RULE_NAME, METRIC_SENSE, AcceptanceReport,
    AcceptanceRule, Threshold, default_rule, evaluate_acceptance, fit_acceptance, read_rule,
    rule_from_dict, rule_to_dict, write_rule
``baselines``
    The alternatives the detector is benchmarked against: image correlation and an ellipse fit.
    BaselineDetection, Method, detect_ellipse, detect_ncc, render_template
``detector``
    Fiducial detection by directed-edge template correlation, pixel then sub-pixel.
    DEFAULT_CANDIDATES, DEFAULT_CANDIDATE_RATIO, DEFAULT_CLIP_QUANTILE, DEFAULT_WINDOW_PX,
    Detection, default_separation, detect_fiducial, detect_fiducials, edge_points,
    resolve_window, sample_image, score_shifts
``ellipse_normal``
    A plate's normal from OpenCV ellipse fits of its rings: the baseline for the plate normal.
    ellipse_normal
``fiducials``
    Fiducials on the arm's tool: concentric ring targets and their geometry.
    Fiducial, Ring, fiducial_from_json, fiducial_to_json, fiducials_from_json, mbcp,
    plane_basis, ring_points_in_tool, triad
``metrics``
    False-positive metrics of a detection, and whether a detection is correct.
    DEFAULT_TOLERANCE_PX, MAX_DETECTABLE_VIEW_ANGLE_DEG, METRIC_NAMES, MIN_DETECTABLE_MINOR_PX,
    DetectionMetrics, detection_metrics, is_correct, is_detectable, metrics_table,
    ring_minor_radius_px, saturation_level
``plate_normal``
    Which way a ring plate faces, measured from its rings in both images.
    DEFAULT_MAX_STDERR_DEG, DEFAULT_MIN_RADIUS_PX, DEFAULT_MIN_VIEW_ANGLE_DEG,
    DEFAULT_CURVATURE_PX2, DEFAULT_SYSTEMATIC_PX, PlateNormal, measure_plate_normal
``score_maps``
    The directed-edge score of KVRes eq. (3) and its two maps, the integer and the 0.1 px one.
    CoarseMap, SearchPoints, check_image, coarse_map, edge_points, fine_cells, fine_map,
    patch_quantiles, sample_image, score_shifts, search_points, steps_at
``template``
    Directed-edge templates of ring fiducials, projected with no rectification.
    CameraLike, Resolution, Template, build_template, build_templates, clear_template_cache,
    view_geometry
"""
