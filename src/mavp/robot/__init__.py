"""The robot that every stage uses, simulated or real.

``interface`` (the ``Robot`` and ``PoseSource`` protocols, ``Observation``, ``Command``),
``kinematics`` (URDF forward kinematics from joint states), ``cameras`` (PINHOLE cameras from
the calibration, the head stereo pair), ``projection`` (the robot's image in a camera: the arm
masks) and ``calibration`` (the calibration file of a real robot, rectification). Everything
here reads the dataset's robot model and calibration; nothing reads the simulator.
"""
