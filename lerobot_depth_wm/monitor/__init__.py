"""`depth-wm monitor`: online surprise of a world model over a stream (a live robot's frames and actions).

online.py (SurpriseMonitor, the Python API), streams.py (bags, robolog folders, LeRobotDatasets read frame
by frame), events.py (threshold calibration, events), cli.py (outputs, timeline, real-time factor).
"""

from lerobot_depth_wm.monitor.online import SurpriseMonitor

__all__ = ["SurpriseMonitor"]
