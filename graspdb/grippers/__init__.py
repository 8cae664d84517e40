"""A gripper as data: the record (sliding or linkage fingers) read from its URDF by its data file
in gripper_data/, and hand collision (the gripper against convex obstacles and the table, a
linkage's swept fingers).

Modules:

- ``gripper``: Grippers as data: the records (see :mod:`graspdb.grippers.gripper_record`) and
  their data files.
- ``gripper_record``: What every gripper record offers (the base class :class:`Gripper`).
- ``hand``: Hand collision: the gripper against convex obstacles (coal), and against a plane.
- ``linkage``: The linkage kind of gripper: one driving joint moves the fingers along arcs.
- ``linkage_sweep``: Hand collision for a linkage gripper
  (:class:`graspdb.grippers.linkage.LinkageGripper`).
- ``linkage_urdf``: Reading a linkage gripper (:class:`graspdb.grippers.linkage.LinkageGripper`)
  from a URDF.
- ``lowest``: A hand's lowest point above a plane, exact, from per-direction candidate vertices
  (compiled in ``_lowest.c``, the numpy version when it is not built).
- ``parallel``: The Franka Hand kind of gripper: two fingers sliding straight along the hand's y
  axis.
- ``urdf``: Reading robot and gripper descriptions: installed packages, URDF elements, meshes.
"""
