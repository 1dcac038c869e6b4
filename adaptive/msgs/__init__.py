"""Minimal ROS message definitions shipped with the package (docs/contracts.md#robot-logs).

ROS 1 bags embed their message definitions, ROS 2 bags written before Iron may not, and
``ff_msgs`` (NASA Astrobee flight software, ``communications/ff_msgs/msg``) is not a standard
type.  These are the field layouts of ``ff_msgs/EkfState`` (the pose estimate on ``/gnc/ekf``) and
``ff_msgs/FamCommand`` (the commanded body wrench on ``/gnc/ctl/command``) in the ``.msg`` syntax;
:mod:`adaptive.bags` uses them when a bag has no definition, and to write bags.  Comments and
constants are left out: they do not change the serialised layout.
"""

from __future__ import annotations

__all__ = ["FF_EKF_STATE", "FF_FAM_COMMAND", "SHIPPED_DEFINITIONS"]

#: ``ff_msgs/EkfState``: body pose and velocities, filter biases and health.
FF_EKF_STATE = """\
std_msgs/Header header
string child_frame_id
geometry_msgs/Pose pose
geometry_msgs/Vector3 velocity
geometry_msgs/Vector3 omega
geometry_msgs/Vector3 gyro_bias
geometry_msgs/Vector3 accel
geometry_msgs/Vector3 accel_bias
float32[15] cov_diag
uint8 confidence
uint8 aug_state_enum
uint8 status
uint8 of_count
uint8 ml_count
geometry_msgs/Pose hr_global_pose
float32[50] ml_mahal_dists
bool estimating_bias
"""

#: ``ff_msgs/FamCommand``: the wrench (body axes) the controller sends to the force allocation.
FF_FAM_COMMAND = """\
std_msgs/Header header
geometry_msgs/Wrench wrench
geometry_msgs/Vector3 accel
geometry_msgs/Vector3 alpha
uint8 status
geometry_msgs/Vector3 position_error
geometry_msgs/Vector3 position_error_integrated
geometry_msgs/Vector3 attitude_error
geometry_msgs/Vector3 attitude_error_integrated
float32 attitude_error_mag
uint8 control_mode
"""

#: Type name (ROS 2 form, as :mod:`rosbags` normalises ROS 1 names) → ``.msg`` text.
SHIPPED_DEFINITIONS = {
    "ff_msgs/msg/EkfState": FF_EKF_STATE,
    "ff_msgs/msg/FamCommand": FF_FAM_COMMAND,
}
