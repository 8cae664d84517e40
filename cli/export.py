"""``graspdb export``: a timed plan as CSV, JSON lines or a ROS-like JointTrajectory."""

from __future__ import annotations

import click

from cli.options import reading_plan


@click.command("export")
@click.argument("plan_path", metavar="PLAN.json", type=click.Path(dir_okay=False))
@click.option(
    "--format",
    "fmt",
    default="csv",
    show_default=True,
    metavar="csv|jsonl|joint-trajectory",
    help="What to write (docs/usage.md: Timed plans).",
)
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="File to write.")
def export_cmd(plan_path, fmt, out):
    """Write the timed trajectory of a found plan for a robot driver."""
    from planner.plans.export import export_plan

    with reading_plan(plan_path):
        info = export_plan(plan_path, fmt, out)
    click.echo(
        f"{info['format']}: {info['samples']} samples every {info['dt']:g} s "
        f"({info['duration_s']:.2f} s) and {info['events']} gripper commands written to {out}"
    )


COMMANDS = [export_cmd]
