"""Seeing a plan: the browser viewer, keyframe pictures, the regrasp-graph figure and
a part's grasps and placements (``graspdb view | render | graph | show --render``).

Modules (the plan file is read by :mod:`planner.plans.planfile`): ``scene`` (robot
visual meshes, table, obstacles, parts and the animation timeline), ``raster`` (a
numpy z-buffer rasteriser and PNG writer: pictures without a display or GPU),
``render`` (keyframe PNGs), ``graph`` (the Fig. 4 SVG), ``partview`` (a part's grasps
and placements), ``simulated`` (a physics replay's poses beside the plan's) and
``viewer`` (the viser browser viewer; viser is imported only there).
"""
