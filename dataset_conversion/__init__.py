"""`depth-wm convert`: one reader per source format composed with one LeRobotDataset v3.0 writer.

Sources: `tartanground` (TartanGround / TartanAir trajectories), `robolog` (the project's folder format for
real robots), `rosbag` (ROS 1 bags, ROS 2 bags, bare MCAP) and `synthetic` (built-in procedural scenes that
are written in the robolog / TartanGround layouts and converted through those readers).
"""

from dataset_conversion.errors import ConversionError

__all__ = ["ConversionError"]
