"""What a pair offers: assembly candidates and why the rejected ones are, a pair build's inputs,
parameters and key, and the grasps valid along an insertion.

Modules:

- ``assembly``: Assembly candidates of a pair: base choice, base placement, insertion direction,
  grasps.
- ``insertion_grasps``: Which of a part's grasps survive its insertion into a placed base: the
  hand (open, closed and as held) against the table and the base, at the retracted and assembled
  poses and along the straight path between them.
- ``pairparams``: What a pair's build reads and is keyed by: its inputs' shapes, parameters and
  key.
"""
