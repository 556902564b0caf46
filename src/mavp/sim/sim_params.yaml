# mavp simulator parameters. Every dataset records the sha256 of this file's resolved content
# (meta/mavp/sim.json), so an experiment can say exactly which simulator produced it.
# Bump `version` whenever a change alters what the simulator produces.
version: 2                  # 2: no multisampling; scalar base integration

timing:
  control_hz: 10.0          # policy / teleoperation / controller rate
  physics_dt: 0.002         # s; 50 physics steps per control step at 10 Hz

base:                       # the executed body-frame velocity differs from the command (real base)
  gain_sigma: 0.06          # per-episode multiplicative gain error per axis (vx, vy, wz), 1 + N(0, s)
  bias_xy_sigma: 0.012      # m/s, per-episode constant bias on vx and vy
  bias_yaw_sigma: 0.015     # rad/s, per-episode constant bias on wz
  noise_xy_sigma: 0.01      # m/s, white noise per control step
  noise_yaw_sigma: 0.01     # rad/s
  bias_only_when_moving: true   # bias acts only while the command is non-zero (a parked base stays put)
  slip_prob: 0.02           # per control step, probability that a slip starts
  slip_factor: [0.4, 0.8]   # executed fraction of the command during a slip
  slip_steps: [2, 5]        # slip duration in control steps
  latency_steps: 1          # control steps between a command and its execution
  max_accel_xy: 1.0         # m/s^2, acceleration limit of the executed velocity
  max_accel_yaw: 2.0        # rad/s^2
  max_speed_xy: 0.6         # m/s
  max_speed_yaw: 1.2        # rad/s

odometry:                   # wheel/visual odometry in an episode-local `odom` frame
  scale_sigma: 0.01         # per-episode scale error of the integrated translation
  yaw_scale_sigma: 0.01     # per-episode scale error of the integrated rotation
  yaw_drift_sigma: 0.002    # rad/s, per-episode slow heading drift while moving
  noise_xy_sigma: 0.002     # m per step, random walk
  noise_yaw_sigma: 0.001    # rad per step

start:                      # the robot's start pose varies between episodes (uniform)
  spread_xy: 0.25           # m, half-width around the task's nominal start
  spread_yaw_deg: 10.0      # deg, half-width

cameras:
  head_size: [320, 240]     # W, H of the head stereo pair (mapping, localisation, odometry)
  wrist_size: [128, 96]     # W, H of the wrist cameras
  msaa_samples: 0           # multisample anti-aliasing: off, since MuJoCo's default 4 nearly doubles the
  #                           cost of a head frame on Mesa llvmpipe, and 1 or 2 cost as much as 4 (docs/results/results.md)
  noise_sigma: 2.0          # grey levels, Gaussian sensor noise
  exposure_sigma: 0.06      # per-episode exposure gain, 1 + N(0, s)
  light_sigma: 0.15         # per-episode scene light intensity, 1 + N(0, s)
  motion_blur_px_per_rad_s: 6.0   # horizontal blur length per rad/s of camera yaw rate
  motion_blur_px_per_m_s: 4.0     # blur length per m/s of base speed

grasp:
  radius_m: 0.025           # a closing gripper grasps an object whose grasp point is this close
  close_threshold: 0.5      # gripper command above this closes

tolerance:                  # placement tolerance tau of a manipulation step (documented per step)
  position_m: 0.03
  yaw_deg: 3.0

conveyor:
  speed_m_s: 0.05

textures:
  size: 256                 # px, procedural texture resolution
  seed: 7                   # texture content is part of the scene, fixed across episodes
