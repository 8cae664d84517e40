"""Shapes and contacts, below every stage: coal convex shapes and their boxes, distances between
surfaces, a part's convex pieces and their error (piece_error: the fidelity measure), exact mesh
contact (signed distance, proven overlap depth) where pieces overlap, the exact insertion sweep
and its Minkowski differences from the pieces' Gauss maps, support polygons on the table.

Modules:

- ``convex``: Coal convex shapes of convex pieces, and the axis-aligned boxes around them.
- ``decompose``: A part's collision geometry: convex pieces, and how far they depart from the
  mesh.
- ``exact_contact``: Exact contact of two triangle meshes: how deep one part goes into the
  other, certified.
- ``exact_sweep``: Straight-line sweeps of one part's mesh against another's, certified on the
  meshes.
- ``minkowski``: The Minkowski difference of two convex pieces as half-spaces, from their Gauss
  maps.
- ``piece_error``: How far convex pieces depart from a part's mesh, both ways
  (``graspdb.geometry.decompose``).
- ``screw_sweep``: The helix sweep: a threaded part turned along its helix
  (:mod:`graspdb.parts.screw`) against the other parts of its assembly, certified along the
  whole helix, not on samples only.
- ``support``: Support polygons on the table: does a part at a pose rest there stably?
- ``surface_distance``: Distances between triangle surfaces: point-to-surface and a sampled
  one-sided Hausdorff.
- ``sweep``: The exact translational sweep of one part's convex pieces against another's.
"""
