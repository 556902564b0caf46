"""Importing recorded robot data (ROS 1 / ROS 2 bags, LeRobot v3 datasets) as mavp datasets.

``config`` reads the robot config (which topics or features hold what), ``rosbag`` and
``lerobot`` read the sources, ``sync`` resamples streams to the control rate, ``episode`` maps
them onto the dataset's features, and ``importer.import_dataset`` writes the dataset.
"""

from mavp.importers.config import RobotConfig, RobotConfigError, Signal, load_robot_config
from mavp.importers.importer import import_dataset
from mavp.importers.sync import SyncError

__all__ = ["RobotConfig", "RobotConfigError", "Signal", "SyncError", "import_dataset", "load_robot_config"]
