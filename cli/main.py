"""The ``graspdb`` command: a click group; each subcommand parses, calls one library
function and formats the result. Errors from the library (GraspdbError) become one
line on stderr and exit status 2."""

from __future__ import annotations

import importlib
import os
import sys

import click

from cli.options import QUICK_EXIT, error_line
from graspdb.errors import GraspdbError


class GraspdbGroup(click.Group):
    """Turns library errors into a one-line message and the error's exit status, and
    click's own usage errors (a bad option value, a path that is a directory) into one
    line and exit status 2 too, instead of click's four-line usage block."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(set(self.commands) | set(COMMAND_MODULES))

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in self.commands and name in COMMAND_MODULES:
            for command in importlib.import_module(COMMAND_MODULES[name]).COMMANDS:
                self.add_command(command)
        return self.commands.get(name)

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


# Each command's module, imported when the command is asked for (PEP 562-like, click's
# lazy group): ``graspdb plan`` loads neither the service's nor the viewer's modules.
# tests/test_online_imports.py checks this table against every module's COMMANDS.
COMMAND_MODULES = {
    "build": "cli.build",
    "db": "cli.db",
    "parts": "cli.show",
    "show": "cli.show",
    "plan": "cli.plan",
    "export": "cli.export",
    "view": "cli.view",
    "render": "cli.view",
    "graph": "cli.view",
    "serve": "cli.serve",
    "token": "cli.token",
    "simulate": "cli.simulate",
}


def main() -> None:
    """The process entry (the ``graspdb`` script, ``python -m cli``). A command that set
    ``QUICK_EXIT`` (``graspdb plan`` of a query) ends the process once its output is
    flushed (``os._exit``), without the interpreter's teardown: its last garbage
    collections over every object the planner's libraries made, and the freeing of
    them all, cost about 40 ms of CPU, more than the floor's whole teardown
    (bench/bench_floor.py). Tests call ``cli`` (click's runner), never this."""
    session: dict = {}
    try:
        cli(prog_name="graspdb", obj=session)
    except SystemExit as exc:
        if session.get(QUICK_EXIT) and (exc.code is None or isinstance(exc.code, int)):
            try:
                sys.stdout.flush()
                sys.stderr.flush()
            except OSError:  # a closed pipe: the interpreter's own exit reports it
                raise exc from None
            os._exit(exc.code or 0)
        raise
