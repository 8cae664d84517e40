"""One part's motion level: the dynamic regrasp graph and its shortest paths (graph), its circles
built and evaluated lazily (part_circles), the motions along a path (part_motions), put together
in PartPlanner (part_planner), composed of explicit objects, no mixins.

Modules:

- ``graph``: The dynamic regrasp graph of one part (the paper's Fig. 4) and its shortest paths.
- ``part_circles``: Building and evaluating one part's circles: the lazy half of the regrasp
  graph.
- ``part_motions``: The motions along one part's regrasp-graph path, hold by hold, and the
  finger checks.
- ``part_planner``: The motion level for one part: its dynamic regrasp graph, and the motions
  along a path.
"""
