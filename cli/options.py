"""Options shared by the commands, and how a front end words a library error.

The commands import their options from here (never from ``cli.main``, which imports
the commands): no import cycle.
"""

from __future__ import annotations

import shlex
from contextlib import contextmanager

import click

from graspdb.errors import GraspdbError, NotFoundError

# graspdb.store.db.ENV_VAR (not imported: the store loads SQLAlchemy, which the commands
# that do not open a database should not pay for; tests/test_cli.py checks they agree)
ENV_VAR = "GRASPDB_DB"

# ctx.obj's key a command sets when its process may end as soon as it has answered
# (cli.main.main): all it wrote is written and closed, nothing is left to finalise.
QUICK_EXIT = "quick_exit"


def _remember_db(ctx: click.Context, _param, value):
    # The group words a NotFoundError's advice with the database the user gave.
    ctx.ensure_object(dict)["db"] = value
    return value


db_option = click.option(
    "--db",
    "db",
    envvar=ENV_VAR,
    default=None,
    metavar="URL",
    callback=_remember_db,
    help=f"Database URL or SQLite path [env {ENV_VAR}; default ./graspdb.sqlite].",
)
json_option = click.option("--json", "as_json", is_flag=True, help="Print JSON.")
seed_option = click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Random seed (the same seed gives the same result).",
)


def error_line(exc: GraspdbError, db: str | None) -> str:
    """The one line the CLI prints for a library error, with the command that helps."""
    msg = str(exc)
    if isinstance(exc, NotFoundError) and exc.command:
        args = [*exc.command, *(["--db", db] if db else [])]
        msg += f": run 'graspdb {shlex.join(args)}'"
        if exc.command[:2] == ["build", "--task"]:
            msg += " (or plan with --build)"
    return f"error: {msg}"


@contextmanager
def reading_plan(plan_path: str):
    """A plan file's structural problems as one line (exit 2), not a traceback.

    planfile.check_plan checks the keys every reader needs; deeper keys (a step's
    circle, a trajectory's positions) are read where they are drawn or exported, so a
    hand-edited or truncated plan can fail there with a KeyError or a TypeError. The
    document is data from a file: such an error names the file and what was wrong."""
    from planner.plans.planfile import PlanFileError

    try:
        yield
    except KeyError as exc:
        raise PlanFileError(f"{plan_path}: not a complete plan: no key {exc}") from None
    except (IndexError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        what = " ".join(str(exc).split())[:160]
        raise PlanFileError(
            f"{plan_path}: not a well-formed plan: a value of the wrong shape or type "
            f"({type(exc).__name__}: {what})"
        ) from None
