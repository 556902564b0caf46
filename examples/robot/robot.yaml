# mavp robot config (schema mavp.robot/1): which recorded streams hold what, for
#   mavp dataset import SOURCE --config examples/robot/robot.yaml --out DATA
# This one describes the simulated robot's topics as tests/data/test_import_rosbag.py writes
# them into a bag; copy it and change the topic names for your robot.
#
# Every signal names exactly one source: `topic:` (a ROS 1 / ROS 2 bag) or `feature:` (a
# LeRobot v3 dataset). `names:` picks its components: JointState joint names, a LeRobot
# feature's component names (meta/info.json), or integer indices. `open:` / `closed:` give a
# gripper's raw value at 0 (open) and 1 (closed). Any signal may set its own `max_gap_s`.
schema: mavp.robot/1
robot_type: mavp_sim
calibration: calibration.yaml     # relative to this file (see calibration.yaml)
control_hz: 10.0                  # the dataset's rate: every stream is resampled to it
max_gap_s: 0.5                    # refuse an episode in which a stream is silent longer than this
clock: header                     # header: message header stamps; receive: bag record times
task: drawer_packing              # task name of imported episodes (or pass --task)
success: true                     # imported demonstrations count as successful

# Cameras: images are taken nearest in time to each control step, then undistorted.
# sensor_msgs/Image or sensor_msgs/CompressedImage; LeRobot: a video feature (images stored in
# parquet are not read).
cameras:
  head_left: {topic: /head/left/image_raw}
  head_right: {topic: /head/right/image_raw}
  wrist_left: {topic: /wrist/left/image_raw}
  wrist_right: {topic: /wrist/right/image_raw}

# observation.state: interpolated linearly to each control step. sensor_msgs/JointState
# (by joint name; messages that lack the names are skipped and counted in the import report,
# and a signal none of whose messages has them all is an error naming the missing joints)
# or Float64MultiArray (by index).
state:
  left_arm: {topic: /joint_states, names: [left_j1, left_j2, left_j3, left_j4, left_j5, left_j6, left_j7]}
  right_arm: {topic: /joint_states, names: [right_j1, right_j2, right_j3, right_j4, right_j5, right_j6, right_j7]}
  gripper:                        # left then right; finger travel 0 m open, 0.04 m closed
    topic: /joint_states
    names: [left_finger_a_joint, right_finger_a_joint]
    open: [0.0, 0.0]
    closed: [0.04, 0.04]
  torso: {topic: /joint_states, names: [torso_lift, torso_yaw]}

# The base's local odometry: nav_msgs/Odometry, geometry_msgs/PoseStamped or
# geometry_msgs/PoseWithCovarianceStamped (robot_localization's output) (planar x, y, yaw),
# interpolated along SE(2); stored relative to the episode's first pose. LeRobot: a feature
# with names for x, y, yaw.
odometry: {topic: /odom}

# Commanded body-frame base velocity: geometry_msgs/Twist or TwistStamped (linear.x, linear.y,
# angular.z), the command nearest in time to each control step. LeRobot: names for vx, vy, wz.
base_velocity: {topic: /cmd_vel}

# Optional recorded targets (nearest in time). Without them the action is the recorded state one
# control period later.
action:
  arm:
    topic: /arm_command
    names: [left_j1, left_j2, left_j3, left_j4, left_j5, left_j6, left_j7,
            right_j1, right_j2, right_j3, right_j4, right_j5, right_j6, right_j7]
  gripper: {topic: /arm_command, names: [left_gripper, right_gripper]}   # already 0 .. 1
  torso: {topic: /arm_command, names: [torso_lift, torso_yaw]}
