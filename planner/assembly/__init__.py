"""The assembly level: the one planning entry for either task format (entry, re-exported as
``planner.plan``), two parts (search, goal_yaws: base choices x candidates x goal yaws) and N
parts (sequence, sequence_plan), what both share (ungraspable: the graspable check; document:
the plan writer; outcome: typed attempts, their proofs and a found attempt's completion), what is
already in place (in_place), the widening levels, their time shares and whether an infeasible
answer is complete (widening), and the found-plan verifier hook (verify).

Modules:

- ``document``: The plan document of a search, for either task format (the writer both share).
- ``entry``: The one planning entry, for either task format: ``plan(db, task, options)`` ->
  ``PlanResult``; the format chosen once.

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
- ``ungraspable``: The check both searches start with: a part no stored grasp lifts where it
  lies has no plan.
- ``verify``: Verifying found plans before answering (``graspdb plan --simulate``).
- ``widening``: The search widens before it answers "not found", and says whether "no plan" is
  shown.
"""
