"""What KVRes reads and writes: dataset folders (format v1), PDS3 and PDS4 products, and the
arm state in PDS labels.

Depends on the subsystems below it (camera, arm, detection's fiducials), never above.

Modules and their public names (import them from the module):

``articulation``
    Arm state from PDS3 labels: joint angles, sol, local time, gravity and the tool frame.
    INVALID_SENTINEL, ArmState, read_articulation, rover_from_host
``dataset``
    Dataset folders in format v1 (``spec/dataset-v1.md``): read, write, and image I/O.
    DEFAULT_ORIENTATION_SPEC_DEG, FORMAT_NAME, FORMAT_VERSION, Dataset, DatasetMeta,
    Measurement, ModelSet, Pose, Problem, copy_unknown_files, decode_image, png_size,
    read_dataset, read_image, write_dataset, write_image
``pds``
    PDS3 products: labels (attached or detached) and their images.
    LabelSource, label_text, load_label, read_image
``pds4``
    Mars 2020 PDS4 products: the XML label beside its image.
    NS, Pds4Label, Sensor, is_pds4_label, read_pds4_image, read_pds4_label
"""
