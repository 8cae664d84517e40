"""Assemblies of N parts (graspdb-task/2): canonical order and checks of the assembled poses,
removals, standing under gravity, the disassembly graph and its search.

Modules:

- ``assembled``: The assembled poses of a graspdb-task/2 assembly: the canonical order of its
  parts, its content keys, and the checks of bad input (interpenetrating parts, a part that
  touches nothing), shared by the builder and the planner.
- ``disassembly``: Assembly sequences by disassembly: stances, removals and the disassembly
  graph.
- ``disassembly_search``: The search of one stance's disassembly graph: the dive, the widening,
  complete nodes.
- ``removal``: Removing one part from a sub-assembly: the straight lines along which it leaves
  the parts that stay, what blocks the others, and the grasps that hold it at both ends.
- ``screw_removal``: Removing a threaded part from a sub-assembly: only by unscrewing it.
- ``standing``: Does a sub-assembly stand on the table, in a stance, under gravity?
"""
