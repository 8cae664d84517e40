"""One query's world and the arm's solvers in it: collision checks of robot, table, boxes and parts
(collision, with coal shapes from geometry), inverse kinematics (ik), RRTConnect and straight
moves (motion).

Modules:

- ``batch_check``: Configurations checked in batches: a sphere first pass in numpy, exact
  coal for whatever it cannot clear (the answer is coal's).
- ``batch_fk``: Forward kinematics of every joint of the whole model for a batch of
  configurations, in numpy.
- ``collision``: Collision world of one planning query: robot, table, static boxes and the
  parts.
- ``geometry``: The collision geometry the world is made of: coal shapes for robot links and
  part pieces, and the records the world keeps for each object (planner/world/collision.py).
- ``ik``: Inverse kinematics to a hand (or any frame) world pose, for one target or a batch.
- ``motion``: Arm motions: joint-space RRTConnect (OMPL) and straight-line Cartesian moves.
- ``spheres``: Conservative sphere models of the robot's collision objects (data files in
  planner/robot/robot_data/spheres/, recomputed when their hull digest is stale).
- ``screw_moves``: Turning a threaded part in along its helix with the arm: the kinematics of
  `screw` moves (issue 26), and the regrasps between them.
"""
