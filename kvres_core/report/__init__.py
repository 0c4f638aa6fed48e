"""What a batch run writes: the detection table, ``report.json``, the cleaned export, and the
orientation table.

The top layer with :mod:`kvres_core.sim`: it reads pipeline results, nothing imports it.

Modules and their public names (import them from the module):

``export``
    What a batch run writes: the detection table, ``report.json`` and the cleaned export.
    DETECTION_COLUMNS, ORIENTATION_COLUMNS, REPORT_FORMAT, REPORT_VERSION, OrientationRow,
    accepted_measurements, build_report, detection_rows, model_set_summary, model_sets_section,
    orientation_summary, poses_section, primary_model_set, write_detections, write_export,
    write_export_dataset, write_orientation_rows, write_orientations, write_report
``orientation_table``
    The HIPS paper's Table I with the plate alone: orientation from the rings against the
    triad's.
    plate_table_one
"""
