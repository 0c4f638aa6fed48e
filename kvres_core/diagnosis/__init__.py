"""Diagnosis: what the model gets wrong, its cause, the extended model and the gain.

:func:`kvres_core.diagnosis.diagnose.diagnose` is the entry point on measurements;
:func:`kvres_core.diagnosis.results.diagnose_results` on a dataset's pipeline results.

Depends on :mod:`kvres_core.hips`, :mod:`kvres_core.pipeline` and everything below them.

Modules and their public names (import them from the module):

``causes``
    Candidate causes of a kinematic-vision residual, as parametric changes to the nominal world.
    CAUSE_KINDS, Cause, CauseKind, Measurements, World, apply_cause, apply_causes,
    candidate_causes, cause_jacobian, cause_jacobians, predict, predict_changed, residual_3d,
    target_points, world_from_models
``changepoint``
    Linear least squares with a time-gated block, and the profile scan over its onset.
    LinearFit, OnsetScan, fit_linear, gate, robust_covariance, scan_onsets
``diagnose``
    Diagnose: what the model gets wrong, its cause, the extended model and the gain.
    DRIVEN, FORMS, Diagnosis, Finding, Term, confirm_findings, diagnose, held_out_summary,
    split_train_test
``findings``
    What a diagnosis found: the terms of its model, the findings and the result.
    DRIFTING_FORMS, DRIVEN, FORMS, SCANNED_FORMS, SLOPED_FORMS, Confound, Diagnosis, Driver,
    Finding, Term, Unexplained, held_out_summary, split_train_test
``lack_of_fit``
    What the extended model still leaves: a lack-of-fit test against the detector's own noise.
    EpipolarNoise, epipolar_noise, lack_of_fit, runs_test, strongest_factor
``measurements``
    A batch of measured target positions, the input of the diagnosis.
    Measurements
``orientation_evidence``
    Orientation residuals as observations of the arm model's parameters, for the diagnosis.
    ORIENTATION_RESIDUALS, OrientationObservations, OrientationRows, camera_turn, detection_z,
    normal_jacobians, orientation_observations, orientation_rows, pose_jacobians,
    predict_normals, with_orientation
``results``
    The diagnosis of a dataset's pipeline results: measurements, report section, extended model.
    DatasetDiagnosis, ExtendedModel, diagnose_results, diagnosis_section, extended_parts,
    measurements_from_results, save_extended_model, separating_data, structure_data
``selection``
    Forward selection of causes and their time forms, with the tests that guard it.
    Option, Problem, choose_form, f_test_p_value, n_params, options_of, rescan, revisit_forms,
    select
``structure``
    Residual structure: the residuals of a model against every factor an analyst looks at.
    FACTOR_UNITS, ResidualStructure, factor_trends, rank_correlation, residual_structure
"""
