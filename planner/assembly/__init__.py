"""The assembly level: two parts (search, goal_yaws: base choices x candidates x goal yaws) and N
parts (sequence, sequence_plan), what is already in place (in_place), the widening levels, their
time shares and whether an infeasible answer is complete (widening), typed attempts and their
proofs (outcome) and the found-plan verifier hook (verify).

Modules:

- ``goal_yaws``: A candidate's goal poses at a yaw about the assembly spot, and the order its
  goal yaws are tried in: a yaw is dropped only on a reach proof, the rest are ranked by one
  batch of local IK probes from the start (for ``planner.assembly.search``).
- ``in_place``: Parts already in place: which goals the task's initial poses already satisfy.
- ``outcome``: What the search reports: one ``Attempt`` per (candidate, yaw) tried or candidate
  left out, their ``Stage`` and ``Cause``, and the distinct causes with their counts.
- ``screw_steps``: A threaded part's steps in an assembly plan (issue 26): carried to its
  thread's start, then turned in along its helix with as few regrasps as the arm allows.
- ``search``: The assembly level: base choices x candidates x goal yaws, with backtracking.
- ``sequence``: The assembly level for assemblies of two or more parts (``graspdb-task/2``).
- ``sequence_plan``: The ``graspdb-plan/2`` plan of a format-2 task, and its summary for people.
- ``verify``: Verifying found plans before answering (``graspdb plan --simulate``).
- ``widening``: The search widens before it answers "not found", and says whether "no plan" is
  shown.
"""
