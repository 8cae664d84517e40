"""Physics replay: a found, timed plan run in MuJoCo with contact, friction and gravity
(``graspdb simulate``, ``graspdb plan --simulate``).

Modules: ``plansteps`` (the plan's moves and their trajectories, checked), ``robot_model``
(the robot's URDF as a MuJoCo model, collision geometry only), ``seams`` (convex pieces
grown across their seams for contact), ``scene`` (robot, parts, table and obstacles
compiled into one model), ``replay`` (the replay itself: arm servoed, fingers within
the gripper's force, parts free), ``measure`` (poses, deviations, finger forces),
``report`` (typed results and their ``graspdb-sim/1`` JSON) and ``verify`` (the replay
as the planner's verifier).
"""
