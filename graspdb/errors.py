"""One exception hierarchy for graspdb and the planner.

Every message is one line that names the problem and, where there is a choice,
lists the valid ones. The CLI prints ``str(exc)`` and exits with ``exc.exit_code``.
"""

from __future__ import annotations


class GraspdbError(Exception):
    """Base class: a problem the user can act on (exit status 2 in the CLI)."""

    exit_code = 2


class MeshError(GraspdbError):
    """A mesh that cannot be used: unreadable, empty, degenerate, leaky or of the wrong scale."""


class PoseError(GraspdbError):
    """A pose with NaN/inf entries, a non-orthonormal rotation, or a malformed spec."""


class TaskError(GraspdbError):
    """A task file that is malformed, of an unknown format version, or physically wrong."""


class NotFoundError(GraspdbError):
    """A part, assembly or gripper that is not in the database (the message lists what is).

    command : the ``graspdb`` arguments that would build what is missing (e.g.
    ``["build", "--task", "paper.toml"]``), or None; each front end phrases its own
    advice from it (the CLI adds ``--db``, the service names the server's database).
    """

    def __init__(self, message: str, *, command: list[str] | None = None):
        super().__init__(message)
        self.command = list(command) if command else None


class SchemaError(GraspdbError):
    """A database whose schema is newer than this code, or that is not a graspdb database."""


class BuildError(GraspdbError):
    """The offline builder could not produce rows for a part or pair."""


class BuildFailed(BuildError):
    """Some items of a build failed; every other item was written (exit status 1).

    ``summary`` is the build's ``BuildSummary`` (every item's report).
    """

    exit_code = 1

    def __init__(self, message: str, summary=None):
        super().__init__(message)
        self.summary = summary


class PlanningError(GraspdbError):
    """The online planner could not run (not: found no plan; that is an infeasible plan)."""


def choices(values) -> str:
    """Format the valid choices for an error message: ``'a', 'b' or 'c'``."""
    vals = [repr(str(v)) for v in values]
    if not vals:
        return "(none)"
    if len(vals) == 1:
        return vals[0]
    return ", ".join(vals[:-1]) + " or " + vals[-1]


class SearchFailure(PlanningError):
    """An outcome of the search, not a fault: this branch has no plan (a motion that
    cannot be made, a part whose regrasp graph ran out of paths). The search catches these
    and reports them as reasons; any other PlanningError is a bug or a misuse and is
    raised."""


class MotionError(SearchFailure):
    """A motion the planner asked for cannot be made: no collision-free path within the time
    budget, a straight line the arm cannot follow (IK, joint jump) or that collides."""

    timed_out = False  # True: the motion only ran out of time, which proves nothing


class MotionTimeout(MotionError):
    """A sampling planner stopped at its time budget without a path (not a proof)."""

    timed_out = True


# --- reliability (issue 24)
class DatabaseLockedError(SchemaError):
    """A database another process kept locked for longer than
    ``tolerances.SQLITE_BUSY_TIMEOUT`` (the service answers 503, as for an unreadable one)."""


class ReadOnlyDatabaseError(SchemaError):
    """A database a command must write (a build, a migration) that this process may not
    write: the file, or the directory its journal goes in, is read-only. Reading it works."""
