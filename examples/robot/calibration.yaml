# mavp camera calibration (schema mavp.calibration/1) for the simulated robot.
# `mavp dataset import` reads this file through mavp.robot.calibration.load_calibration and
# writes it into the dataset as meta/mavp/calibration.json (the same keys the simulator writes),
# so mapping and localisation see an imported dataset exactly as a simulated one.
#
# Units: metres, radians, pixels. Camera axes follow OpenCV: x right, y down, z forward.
schema: mavp.calibration/1

# Where the principal point is measured from: `opencv` (default; OpenCV calibrateCamera, ROS
# camera_info, Kalibr: the centre of the top-left pixel is (0, 0)) or `colmap` ((0.5, 0.5)).
pixel_convention: opencv

robot:
  urdf: robot.urdf              # path relative to this file; visuals as box/cylinder/sphere
  base_link: base_link          # the planar base frame (REP-105), on the floor
  head_link: head_link          # the link that carries the head stereo pair
  # Which URDF joints observation.state holds, in its order (mavp.data.features.STATE_NAMES):
  # 7 left arm joints, 7 right arm joints, then torso lift and yaw. Each gripper's state value
  # (0 open .. 1 closed) drives its finger joints to value * gripper_travel_m.
  state_joints:
    left_arm: [left_j1, left_j2, left_j3, left_j4, left_j5, left_j6, left_j7]
    right_arm: [right_j1, right_j2, right_j3, right_j4, right_j5, right_j6, right_j7]
    torso: [torso_lift, torso_yaw]
    grippers:
      left: [left_finger_a_joint, left_finger_b_joint]
      right: [right_finger_a_joint, right_finger_b_joint]
  gripper_travel_m: 0.04

# One entry per camera. model: PINHOLE (no distortion), OPENCV (distortion: k1 k2 p1 p2 [k3 ...],
# OpenCV's radial-tangential model) or FISHEYE (distortion: k1 k2 k3 k4, OpenCV's equidistant
# model). Images from OPENCV / FISHEYE cameras are undistorted to pinhole images on import.
# link_from_cam maps camera coordinates into `parent_link`: give it as
#   {xyz: [x, y, z], rpy: [roll, pitch, yaw]}   (URDF convention, R = Rz(yaw) Ry(pitch) Rx(roll)),
#   {xyz: [x, y, z], quat_xyzw: [x, y, z, w]}, or a 4x4 matrix (rows).
cameras:
  head_left:
    width: 320
    height: 240
    model: PINHOLE
    fx: 199.71353788206216
    fy: 199.71353788206216
    cx: 159.5
    cy: 119.5
    parent_link: head_link
    link_from_cam: {xyz: [0.05, 0.05, 0.0], rpy: [-1.5707963267948966, 0.0, -1.5707963267948966]}
  head_right:
    width: 320
    height: 240
    model: PINHOLE
    fx: 199.71353788206216
    fy: 199.71353788206216
    cx: 159.5
    cy: 119.5
    parent_link: head_link
    link_from_cam: {xyz: [0.05, -0.05, 0.0], rpy: [-1.5707963267948966, 0.0, -1.5707963267948966]}
  wrist_left:
    width: 128
    height: 96
    model: PINHOLE
    fx: 62.55481789637788
    fy: 62.55481789637788
    cx: 63.5
    cy: 47.5
    parent_link: left_link7
    link_from_cam: {xyz: [0.045, 0.0, -0.03], rpy: [-2.5915926535897933, 0.0, 1.5707963267948963]}
  wrist_right:
    width: 128
    height: 96
    model: PINHOLE
    fx: 62.55481789637788
    fy: 62.55481789637788
    cx: 63.5
    cy: 47.5
    parent_link: right_link7
    link_from_cam: {xyz: [0.045, 0.0, -0.03], rpy: [-2.5915926535897933, 0.0, 1.5707963267948963]}

# The head stereo pair: mapping builds a rig from it, metric scale comes from the baseline.
# The baseline must agree with the two extrinsics within 2 mm. rectify: true rotates both
# images so that the pair is row-aligned (needed when the two cameras are not parallel).
stereo:
  left: head_left
  right: head_right
  baseline_m: 0.10
  rectify: false
