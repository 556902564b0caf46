"""The robot that every stage uses, simulated or real.

``interface`` (the ``Robot`` and ``PoseSource`` protocols, ``Observation``, ``Command``),
``kinematics`` (URDF forward kinematics from joint states), ``cameras`` (PINHOLE cameras from
the calibration, the head stereo pair), ``projection`` (the robot's image in a camera: the arm
masks), ``calibration`` (the calibration file of a real robot, rectification) and
``calib_check`` (``mavp calib check``: the projected model drawn over recorded images).
Everything here reads the dataset's robot model and calibration; nothing reads the simulator.
"""
