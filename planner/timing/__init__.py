"""Time: jerk-limited trajectories of a joint path (trajectory, from the ruckig profiles and
splines of profile) and timing a found plan's moves (timeplan).

Modules:

- ``profile``: Building blocks of the timing (``planner.timing.trajectory``): 1-DoF jerk-limited
  ruckig profiles evaluated in numpy, the speeds they reach, the C2 cubic spline through a chain
  of waypoints (chord-length parameter), and the time-optimal lower bound along a polyline that
  the bench compares trajectories with.
- ``timeplan``: Timing a found plan: a `trajectory` on every move and the plan's execution time.
- ``trajectory``: Time parameterisation of a joint path: a jerk-limited trajectory sampled every
  dt.
"""
