"""One planning query set up: a task resolved against the database (problem for graspdb-task/1,
sequence_problem for /2) and what the query shares (context: options, clock, statistics, the
solvers bound to its robot and world).

Modules:

- ``context``: What one planning query shares: its options, clock, statistics, and the solvers
  bound to its robot and world (IK, RRTConnect, straight moves), with the bookkeeping that turns
  a failed motion into a reason.
- ``problem``: A task resolved against the database: the parts' stored grasps, placements and
  convex pieces, the pair's assembly candidates, and the robot.
- ``sequence_problem``: A ``graspdb-task/2`` task resolved against the database: its parts
  (initial poses checked), the assembled poses (checked as the builder does) and the stored
  disassembly graph, indexed for the online search (``planner.assembly.sequence``).
"""
