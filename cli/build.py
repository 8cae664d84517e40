"""``graspdb build``: the offline builder."""

from __future__ import annotations

import dataclasses
import sys

import click

from cli.options import db_option, json_option
from cli.output import echo_json


class _Bars:
    """One progress bar per part on stderr (silent when stderr is not a terminal)."""

    def __init__(self) -> None:
        self.bar = None
        self.name = None

    def __call__(self, name: str, stage: str, frac: float) -> None:
        from tqdm import tqdm

        if name != self.name:
            self.close()
            self.name = name
            self.bar = tqdm(
                total=100,
                desc=name,
                file=sys.stderr,
                leave=False,
                disable=None,
                bar_format="{desc}: {bar} {postfix}",
            )
        self.bar.set_postfix_str(stage)
        self.bar.update(int(frac * 100) - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def summary(rep) -> str:
    counts = f"{rep.n_grasps} grasps, {rep.n_placements} placements"
    if rep.status == "unchanged":
        return f"{rep.name}: unchanged ({counts}); nothing to do (--force rebuilds)"
    fixed = ""
    if rep.repair is not None and rep.repair.changed:
        fixed = f"; repaired: {rep.repair.summary()}"
    elif rep.repaired:
        fixed = f"; repaired: {', '.join(rep.repaired)}"
    return f"{rep.name}: {rep.status}: {counts} in {rep.seconds:.2f} s{fixed}"


def disassembly_summary(rep) -> str:
    """One line (two when no sequence exists) about an assembly's disassembly graph."""
    parts = "+".join(rep.parts)
    if rep.status == "unchanged":
        head = f"{parts}: unchanged"
    else:
        head = f"{parts}: {rep.status} in {rep.seconds:.2f} s"
    line = (
        f"{head}: {rep.stances} of {rep.all_stances} stances usable, {rep.searched} searched: "
        f"{rep.nodes} sub-assemblies, {rep.edges} removals checked ({rep.rejected} "
        f"rejected), a disassembly sequence in {rep.sequences}"
    )
    if not rep.sequences:
        line += f"\n  no sequence: {rep.why}"
    return line


def pair_summary(rep) -> str:
    counts = f"{rep.accepted} candidates, {rep.rejected} rejected"
    if rep.status == "unchanged":
        return f"{rep.part_a}+{rep.part_b}: unchanged ({counts}); nothing to do (--force rebuilds)"
    return f"{rep.part_a}+{rep.part_b}: {rep.status}: {counts} in {rep.seconds:.2f} s"


@click.command("build")
@click.argument("meshes", nargs=-1, type=click.Path(dir_okay=False))
@click.option(
    "--name", "names", multiple=True, help="Part name (once per mesh; default: file stem)."
)
@db_option
@click.option("--mu", type=float, default=None, help="Friction coefficient [default 0.3].")
@click.option(
    "--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Sampling seed."
)
@click.option(
    "--scale",
    type=float,
    default=1.0,
    show_default=True,
    help="Multiply vertices by this (0.001 for a mesh in millimetres).",
)
@click.option("--samples", type=int, default=None, help="Surface samples per part [default 2000].")
@click.option(
    "--max-repair",
    "max_repair",
    type=float,
    default=None,
    metavar="MM",
    help="Accept a mesh repair that moves the surface by up to MM millimetres (Hausdorff) "
    "[default: 1 % of the part's bounding-box diagonal].",
)
@click.option("--force", is_flag=True, help="Rebuild parts that are unchanged.")
@click.option(
    "--task",
    "task",
    type=click.Path(dir_okay=False),
    default=None,
    help="Build what this task needs: its parts and their pair (or disassembly graph).",
)
@json_option
def build_cmd(meshes, names, db, mu, seed, scale, samples, max_repair, force, task, as_json):
    """Build force-closure grasps and stable placements for each MESH.

    With --task TASK.toml: build the task's parts (named by their file stems) and
    the assembly candidates of the pair at the task's relative pose (graspdb-task/1), or
    the assembly's stances and disassembly graph (graspdb-task/2).
    """
    # Imported here: the builder's dependencies (coacd, scipy, coal) load only when used.
    from graspdb.build import BuildParams, build_parts, build_task, load_parts
    from graspdb.store import Database

    if task is not None and (meshes or names or scale != 1.0):
        raise click.UsageError(
            "--task builds the task's own meshes: give no MESH, --name or --scale"
        )
    if task is None and not meshes:
        raise click.UsageError("give at least one MESH (or --task TASK.toml)")
    if max_repair is not None and not max_repair >= 0:  # also NaN
        raise click.BadParameter(f"must be a distance >= 0 in mm, got {max_repair}",
                                 param_hint="--max-repair")  # fmt: skip
    max_m = None if max_repair is None else max_repair * 1e-3
    kw = dict(seed=seed)
    if mu is not None:
        kw["mu"] = mu
    if samples is not None:
        kw["n_samples"] = samples
    params = BuildParams(**kw)
    bars = _Bars()
    out = [] if as_json else None

    def on_report(rep) -> None:
        bars.close()
        if out is None:
            click.echo(summary(rep))
        else:
            out.append(
                dict(
                    name=rep.name,
                    status=rep.status,
                    grasps=rep.n_grasps,
                    placements=rep.n_placements,
                    seconds=round(rep.seconds, 3),
                    repaired=list(rep.repaired),
                    repair=None if rep.repair is None else rep.repair.to_dict(),
                    timings=rep.timings,
                )
            )

    if task is not None:
        with Database(db, create=True) as database:
            try:
                rep = build_task(
                    database,
                    task,
                    params,
                    force=force,
                    progress=bars,
                    on_report=on_report,
                    max_repair=max_m,
                )
            finally:
                bars.close()
        dis = getattr(rep, "disassembly", None)
        if dis is not None:  # a graspdb-task/2 task
            if out is None:
                click.echo(disassembly_summary(dis))
            else:
                out.append(dict(disassembly=dataclasses.asdict(dis)))
                echo_json(out)
            return
        if out is None:
            click.echo(pair_summary(rep.pair))
        else:
            out.append(
                dict(
                    pair=[rep.pair.part_a, rep.pair.part_b],
                    status=rep.pair.status,
                    accepted=rep.pair.accepted,
                    rejected=rep.pair.rejected,
                    seconds=round(rep.pair.seconds, 3),
                )
            )
            echo_json(out)
        return
    parts = load_parts(list(meshes), list(names) if names else None, scale=scale, max_repair=max_m)
    with Database(db, create=True) as database:
        try:
            build_parts(database, parts, params, force=force, progress=bars, on_report=on_report)
        finally:
            bars.close()
    if out is not None:
        echo_json(out)


COMMANDS = [build_cmd]
