"""Time: jerk-limited trajectories of a joint path (trajectory, from the ruckig profiles and
splines of profile) and timing a found plan's moves (timeplan).

Modules:

- ``dense``: Timing a dense chain of waypoints that must stay in a narrow band (a screw move's
  IK waypoints along its helix): one spline run per smooth stretch, chord-centred samples
  checked by the caller, stops only at sharp corners and locally where no speed holds.
- ``profile``: Building blocks of the timing (``planner.timing.trajectory``): 1-DoF jerk-limited
  ruckig profiles evaluated in numpy, the speeds they reach, the C2 cubic spline through a chain
  of waypoints (chord-length parameter), and the time-optimal lower bound along a polyline that
  the bench compares trajectories with.
- ``timeplan``: Timing a found plan: a `trajectory` on every move and the plan's execution time.
- ``trajectory``: Time parameterisation of a joint path: a jerk-limited trajectory sampled every
  dt.
"""
