"""``graspdb plan``: the online planner."""

from __future__ import annotations

import dataclasses
import gc
from contextlib import contextmanager
from pathlib import Path

import click

from cli.options import QUICK_EXIT, db_option, seed_option
from cli.output import json_text
from graspdb import tolerances as tol


@contextmanager
def _collector_spared():
    """The planner's imports make tens of thousands of objects that live as long as the
    process (modules, classes, functions); the cyclic collector would scan them again at
    each of its full passes while the query runs (about 15 ms of a 0.5 s process). So it
    is off while they are made, and they are then left out of its passes (``gc.freeze``)
    until the command ends (``gc.unfreeze``: a caller that goes on, a test's CliRunner,
    gets them back under collection). Results do not depend on it: nothing here has a
    finaliser that the planner relies on."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if enabled:
            gc.enable()


@click.command("plan")
@click.argument("task_path", metavar="TASK.toml", type=click.Path(dir_okay=False))
@db_option
@click.option(
    "--out",
    "out",
    type=click.Path(dir_okay=False),
    default=None,
    help="Write the plan JSON to this file.",
)
@seed_option
@click.option(
    "--time-limit",
    type=click.FloatRange(min=0, min_open=True),
    default=tol.PLAN_TIME_LIMIT,
    show_default=True,
    help="Seconds for the whole search.",
)
@click.option(
    "--dt",
    type=float,
    default=tol.TRAJECTORY_DT,
    show_default=True,
    help="Sampling period [s] of the moves' trajectories, in (0, 0.05].",
)
@click.option("--best", is_flag=True, help="Try every candidate; return the cheapest plan.")
@click.option(
    "--rotations",
    type=click.IntRange(min=1),
    default=tol.PLACEMENT_ROTATIONS,
    show_default=True,
    help="Middle-layer yaws per placement.",
)
@click.option(
    "--build",
    "build_first",
    is_flag=True,
    help="Build the task's parts and pair (for its robot's gripper) first if they are missing.",
)
@click.option(
    "--simulate",
    is_flag=True,
    help="Replay each found plan in MuJoCo before answering (graspdb simulate, 2 mm / 2 deg); "
    "one that fails is dropped and the search goes on. Verdicts in search.simulation.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the plan JSON to stdout.")
def plan_cmd(
    task_path, db, out, seed, time_limit, dt, best, rotations, build_first, simulate, as_json
):
    """Plan the assembly in TASK.toml; exit 0 if a plan is found, 1 if it is shown that
    none exists, 3 if none was found within the limits (time, caps: search.complete false).

    A graspdb-task/1 task (two parts) gives a graspdb-plan/1 plan; a graspdb-task/2
    task (two or more) a graspdb-plan/2 plan with its assembly sequence."""
    if not (build_first or simulate):  # a query alone: nothing left to finalise at exit
        click.get_current_context().ensure_object(dict)[QUICK_EXIT] = True
    with _collector_spared():
        # Imported here so that other commands do not load pinocchio, coal and OMPL.
        from graspdb.parts.task import load_task
        from graspdb.store import Database
        from planner import Options, plan
    try:
        task = load_task(task_path)
        opts = Options(seed=seed, time_limit=time_limit, best=best, rotations=rotations, dt=dt)
        if build_first:
            from planner.robot.build import build_for_task

            with Database(db, create=True) as database:
                build_for_task(database, task)
        with Database(db) as database:
            if simulate:  # MuJoCo is loaded only when asked for
                from planner.sim.verify import simulation_verifier

                opts = dataclasses.replace(opts, verify=simulation_verifier(database, seed=seed))
            result = plan(database, task, opts)
        text = json_text(result.document)
        if out:
            Path(out).write_text(text + "\n")
        if as_json:
            click.echo(text)
        else:
            click.echo(result.summary)
            if out:
                click.echo(f"plan written to {out}")
        raise SystemExit(int(result.exit))
    finally:
        gc.unfreeze()  # the imports' objects under collection again


COMMANDS = [plan_cmd]
