"""The arm: its model as data, its kinematics with gravity deflection, and their Jacobians.

Depends on the foundation only (``transforms``, ``errors``).

Modules and their public names (import them from the module):

``jacobian``
    Jacobians of a fiducial's position in the rover frame, for fitting arm effects.
    PARAM_GROUPS, apply_param_deltas, fiducial_jacobian_joints, fiducial_jacobian_params,
    param_names
``kinematics``
    Arm model: standard Denavit-Hartenberg kinematics with a first-order gravity-deflection
    term.
    MER_TOOLS, ArmModel, Joint, Kinematics, RigidPose, apply_arm_changes, arm_from_dict,
    arm_to_dict, attitude_from_gravity, centres_of_mass, dh_frames, fiducial_in_rover,
    flat_inputs, forward_kinematics, gravity_torques, gravity_vector, mer_arm, mer_tool,
    mer_tool_from_frame, read_arm, torques_from_frames, within_limits, write_arm
``model``
    The arm model as data: :class:`Joint`, :class:`RigidPose`, :class:`ArmModel` and
    ``arm.json`` I/O.
    CONVENTION, MARS_GRAVITY_M_S2, ArmModel, Joint, RigidPose, arm_from_dict, arm_to_dict,
    read_arm, write_arm
"""
