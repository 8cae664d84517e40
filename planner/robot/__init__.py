"""The robot as data: the arm's spec and kinematics (arm), the built-in robots' data files in
robot_data/ (robots), vectorised FK and Jacobians (kinematics), and building what a task needs
for its robot's gripper (build).

Modules:

- ``arm``: The arm as data (`RobotSpec`) and its kinematics (`Robot`).
- ``build``: Building what a task needs for its robot.
- ``kinematics``: Vectorised forward kinematics and Jacobians of a serial revolute arm, many q
  at once.
- ``robots``: The built-in robots: their data files (``planner/robot/robot_data/NAME.toml``) and
  a cache of loaded models.
"""
