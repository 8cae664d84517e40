"""What one part offers: force-closure grasps (from surface samples and where lines through the
mesh leave it), stable placements and the grasps usable in each, and gravity (does a released
part stay where it is put).

Modules:

- ``grasps``: Force-closure grasps of a free part, and hand collision checks (coal).
- ``gravity``: Gravity: does a part released where the assembly puts it stay there?
- ``mesh_rays``: Where lines through a mesh leave its material, and the surface samples they
  start from.
- ``placements``: Stable placements of a part on the table, and the grasps usable in each.
"""
