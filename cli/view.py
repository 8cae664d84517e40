"""``graspdb view | render | graph``: see a plan (browser viewer, keyframe PNGs, graph SVG)."""

from __future__ import annotations

import signal

import click

from cli.options import reading_plan

plan_arg = click.argument("plan_path", metavar="PLAN.json", type=click.Path(dir_okay=False))


@click.command("view")
@plan_arg
@click.option("--port", type=int, default=8080, show_default=True, help="HTTP port.")
@click.option(
    "--host", default="127.0.0.1", show_default=True, help="Address to bind (0.0.0.0: all)."
)
@click.option(
    "--simulated",
    "report",
    type=click.Path(dir_okay=False),
    default=None,
    help="A graspdb simulate report of the plan (--out): its part poses as green ghosts.",
)
def view_cmd(plan_path, port, host, report) -> None:
    """Animate a found plan in the browser (play, pause, step, scrub); Ctrl-C stops."""
    from planner.viz.viewer import open_viewer

    with reading_plan(plan_path):
        viewer = open_viewer(plan_path, host, port, report)
    # SIGTERM stops the server as cleanly as Ctrl-C does
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    click.echo(f"viewer at {viewer.url} (Ctrl-C to stop)")
    try:
        viewer.wait()
    except KeyboardInterrupt:
        click.echo("stopped")


@click.command("render")
@plan_arg
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Folder.")
@click.option("--size", default="800x600", show_default=True, help="WIDTHxHEIGHT in pixels.")
@click.option(
    "--simulated",
    "report",
    type=click.Path(dir_okay=False),
    default=None,
    help="A graspdb simulate report of the plan (--out): one more picture, of its final state.",
)
def render_cmd(plan_path, out_dir, size, report) -> None:
    """PNG pictures of a found plan's keyframes: each grasp, each release, the end."""
    from planner.viz.render import parse_size, render_keyframes

    with reading_plan(plan_path):
        pictures = render_keyframes(plan_path, out_dir, parse_size(size), report)
    for p in pictures:
        click.echo(f"{p.path}  {p.title}")


@click.command("graph")
@plan_arg
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="SVG file.")
def graph_cmd(plan_path, out) -> None:
    """Draw a found plan's regrasp graphs as SVG, one panel per part (the paper's Fig 4)."""
    from planner.viz.graph import write_graph

    with reading_plan(plan_path):
        path = write_graph(plan_path, out)
    click.echo(f"graph written to {path}")


COMMANDS = [view_cmd, render_cmd, graph_cmd]
