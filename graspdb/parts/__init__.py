"""What the user hands in: mesh files read within size caps, checked, repaired and identified as
parts, and graspdb-task/1 and /2 tasks read and validated.

Modules:

- ``inputs``: Reading an input file within a size cap: one ``fstat`` and a bounded read, before
  any parsing, so that a path to a directory, a device (``/dev/zero`` never ends), a FIFO
  (``open`` would wait for a writer) or a huge file is refused in bounded time and memory with
  one line naming it.
- ``mesh_header``: What a mesh file declares, checked before it is parsed: a binary STL's
  triangle count, a PLY or OFF header's element counts, a 3MF archive's unpacked size.
- ``mesh_ops``: The mesh operations of the repair (``graspdb.parts.repair``): welding, bad
  faces, cracks, sheets, winding, hole filling, crossing triangles and uniting shells.
- ``part``: Parts: loading and validating meshes, hashing, mass properties, convex pieces.
- ``repair``: Mesh repair: make a real-world mesh a closed, consistently wound solid, and say
  what changed.
- ``screw``: Screw joints (format 2, ../shared/formats/README.md "Screw joints"): a threaded
  part's helix into the assembly, read from a task's ``screw`` key and validated as the format
  says.
- ``task``: Reading and validating ``graspdb-task/1`` and ``graspdb-task/2`` tasks
  (../shared/formats/README.md).
"""
