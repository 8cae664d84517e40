"""``graspdb simulate``: replay a found, timed plan in MuJoCo and say whether it works."""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from cli.options import db_option, json_option, seed_option


@click.command("simulate")
@click.argument("plan_path", metavar="PLAN.json", type=click.Path(dir_okay=False))
@db_option
@click.option("--out", "out", type=click.Path(dir_okay=False), help="Write the report JSON here.")
@json_option
@click.option(
    "--realtime-factor",
    "target_rtf",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Speed expected (simulated / wall time): reported with whether it was met; "
    "the replay never waits.",
)
@seed_option
@click.option(
    "--max-mm",
    type=click.FloatRange(min=0, min_open=True),
    default=2.0,
    show_default=True,
    help="Most a part may slip in the hand, move unheld or miss its final pose [mm].",
)
@click.option(
    "--max-deg",
    type=click.FloatRange(min=0, min_open=True),
    default=2.0,
    show_default=True,
    help="The same for rotations [degrees].",
)
def simulate_cmd(plan_path, db, out, as_json, target_rtf, seed, max_mm, max_deg):
    """Replay PLAN.json in MuJoCo (contact, friction, gravity). Exit 0 when it works,
    1 when it does not (naming the first step and part), 2 for bad input."""
    from graspdb.store import Database
    from planner.plans.planfile import load_plan
    from planner.sim.replay import simulate_plan
    from planner.sim.report import Thresholds

    doc = load_plan(plan_path)
    th = Thresholds(max_mm * 1e-3, math.radians(max_deg))
    with Database(db) as database:
        report = simulate_plan(
            doc,
            database,
            thresholds=th,
            seed=seed,
            where=str(plan_path),
            target_realtime_factor=target_rtf,
        )
    data = report.to_dict()
    if out:
        Path(out).write_text(json.dumps(data, indent=1))
    if as_json:
        click.echo(json.dumps(data, indent=1))
    else:
        click.echo(report.summary())
        if out:
            click.echo(f"report written to {out}")
    raise SystemExit(0 if report.failure is None else 1)


COMMANDS = [simulate_cmd]
