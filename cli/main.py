"""The ``graspdb`` command: a click group; each subcommand parses, calls one library
function and formats the result. Errors from the library (GraspdbError) become one
line on stderr and exit status 2."""

from __future__ import annotations

import click

from cli.options import error_line
from graspdb.errors import GraspdbError


class GraspdbGroup(click.Group):
    """Turns library errors into a one-line message and the error's exit status, and
    click's own usage errors (a bad option value, a path that is a directory) into one
    line and exit status 2 too, instead of click's four-line usage block."""

    def invoke(self, ctx: click.Context):
        ctx.ensure_object(dict)
        try:
            return super().invoke(ctx)
        except GraspdbError as exc:
            click.echo(error_line(exc, ctx.obj.get("db")), err=True)
            ctx.exit(exc.exit_code)
        except click.ClickException as exc:
            sub = exc.ctx.command_path if getattr(exc, "ctx", None) else ctx.command_path
            message = " ".join(exc.format_message().split())
            click.echo(f"error: {message} (see '{sub} --help')", err=True)
            ctx.exit(2)


@click.group(cls=GraspdbGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="graspdb")
def cli() -> None:
    """graspdb: grasp/placement database and regrasp planner for single-arm assembly."""


def _register() -> None:
    # Each command module imports its heavy libraries inside its commands, so importing
    # them all here is cheap; a broken module fails loudly instead of vanishing.
    from cli import build, db, export, plan, serve, show, simulate, token, view

    for mod in (build, db, show, plan, export, view, serve, token, simulate):
        for command in mod.COMMANDS:
            cli.add_command(command)


_register()


def main() -> None:
    cli(prog_name="graspdb")
