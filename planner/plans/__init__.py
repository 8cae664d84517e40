"""The plan document: graspdb-plan/1 written step by step and summarised (plan), read back
(planfile), and a timed plan exported for robot drivers (export).

Modules:

- ``export``: Exporting a timed plan for robot drivers: CSV, JSON lines, a ROS-like
  JointTrajectory.
- ``plan``: The ``graspdb-plan/1`` writer (../shared/formats/README.md) and the human summary.
- ``planfile``: Reading a plan file back (either format), checking what display, export
  and replay read, and the steps' labels.
"""
