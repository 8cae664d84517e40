"""One planning query set up: a task resolved against the database (problem for graspdb-task/1,
sequence_problem for /2), what the query shares (context: options, clock, statistics, the
solvers bound to its robot and world) and setting it up for either format (setup).

Modules:

- ``context``: What one planning query shares: its options, clock, statistics, and the solvers
  bound to its robot and world (IK, RRTConnect, straight moves), with the bookkeeping that turns
  a failed motion into a reason.
- ``problem``: A task resolved against the database: the parts' stored grasps, placements and
  convex pieces, the pair's assembly candidates, and the robot.
- ``sequence_problem``: A ``graspdb-task/2`` task resolved against the database: its parts
  (initial poses checked), the assembled poses (checked as the builder does) and the stored
  disassembly graph, indexed for the online search (``planner.assembly.sequence``).
- ``setup``: Setting up one planning query, for either task format: the gripper check, the robot,
  the world, the checks of the initial state, the query's ``Context``.
"""
