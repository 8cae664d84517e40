"""``graspdb build``: the offline builder."""

from __future__ import annotations

import dataclasses
import json
import os
import sys

import click

from cli.options import db_option, json_option
from graspdb import tolerances as tol


class _Stages:
    """One part's stages on stderr, for a build of one item in this process."""

    def __init__(self) -> None:
        self.bar = None
        self.name = None
        self.enabled = False

    def __call__(self, name: str, stage: str, frac: float) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        if name != self.name:
            self.close()
            self.name = name
            self.bar = tqdm(
                total=100,
                desc=name,
                file=sys.stderr,
                leave=False,
                disable=None,  # quiet when stderr is not a terminal
                bar_format="{desc}: {bar} {postfix}",
            )
        self.bar.set_postfix_str(stage)
        self.bar.update(int(frac * 100) - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class _Output:
    """A line (or a JSON line) per finished item; a bar (done/total, rate, ETA) on stderr
    for builds of more than one item, quiet when stderr is not a terminal."""

    def __init__(self, as_json: bool):
        self.as_json = as_json
        self.stages = _Stages()
        self.bar = None
        self.done = 0
        self.total = 0

    def on_plan(self, plan) -> None:
        from tqdm import tqdm

        self.total += len(plan.items)  # tasks for two grippers: a plan for each
        todo = len(plan.todo)
        if self.bar is not None:
            self.bar.total += todo
            self.bar.refresh()
        elif todo > 1 and not self.as_json:
            self.bar = tqdm(
                total=todo,
                desc="build",
                unit="item",
                file=sys.stderr,
                disable=None,  # quiet when stderr is not a terminal
                **_size(),
            )
        else:
            self.stages.enabled = not self.as_json

    def on_report(self, rep) -> None:
        from graspdb.build.sequence_build import DisassemblyReport

        self.stages.close()
        if isinstance(rep, DisassemblyReport):  # after the plan's items: not counted
            click.echo(json.dumps(item_record(rep)) if self.as_json else summary(rep))
            return
        self.done += 1
        if self.as_json:
            line = json.dumps(dict(item_record(rep), done=self.done, total=self.total))
        else:
            line = summary(rep)
        if self.bar is not None and not self.bar.disable:
            self.bar.write(line, file=sys.stdout)
        else:
            click.echo(line)
        if self.bar is not None and rep.status != "unchanged":
            self.bar.update(1)

    def close(self) -> None:
        self.stages.close()
        if self.bar is not None:
            self.bar.close()


def _size() -> dict:
    """tqdm's ncols and nrows for stderr: 80 x 24 where the terminal reports 0 x 0 (a bare
    pseudo-terminal; tqdm would then draw nothing), tqdm's own choice otherwise."""
    try:
        size = os.get_terminal_size(sys.stderr.fileno())
    except (OSError, ValueError, AttributeError):
        return {}
    return dict(ncols=size.columns or 80, nrows=size.lines or 24)


def item_record(rep) -> dict:
    """One finished item as JSON: a part, a pair or an assembly's disassembly graph."""
    from graspdb.build.builder import BuildReport
    from graspdb.build.sequence_build import DisassemblyReport

    if isinstance(rep, DisassemblyReport):
        return dict(kind="disassembly", **dataclasses.asdict(rep))
    if isinstance(rep, BuildReport):
        out = dict(
            kind="part",
            name=rep.name,
            status=str(rep.status),
            gripper=rep.gripper,
            also_rebuilt=list(rep.also_rebuilt),
            grasps=rep.n_grasps,
            placements=rep.n_placements,
            seconds=round(rep.seconds, 3),
            repaired=list(rep.repaired),
            repair=None if rep.repair is None else rep.repair.to_dict(),
            timings=rep.timings,
        )
    else:
        out = dict(
            kind="pair",
            pair=[rep.part_a, rep.part_b],
            gripper=rep.gripper,
            status=str(rep.status),
            accepted=rep.accepted,
            rejected=rep.rejected,
            seconds=round(rep.seconds, 3),
            carried=rep.carried,
            contacts=list(rep.contacts),
        )
    if rep.error:
        out["error"] = rep.error
    return out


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
        f"rejected), a disassembly sequence in {rep.sequences}, for {rep.gripper}"
    )
    for note in rep.contacts:
        line += f"; {note}"
    if not rep.sequences:
        line += f"\n  no sequence: {rep.why}"
    return line


def summary(rep) -> str:
    from graspdb.build.builder import BuildReport
    from graspdb.build.sequence_build import DisassemblyReport

    if isinstance(rep, DisassemblyReport):
        return disassembly_summary(rep)
    if isinstance(rep, BuildReport):
        counts = f"{rep.n_grasps} grasps for {rep.gripper}, {rep.n_placements} placements"
        label = rep.name
    else:
        counts = f"{rep.accepted} candidates, {rep.rejected} rejected, for {rep.gripper}"
        label = f"{rep.part_a}+{rep.part_b}"
    if rep.status == "failed":
        return f"{label}: failed: {rep.error}"
    if rep.status == "unchanged":
        return f"{label}: unchanged ({counts}); nothing to do (--force rebuilds)"
    fixed = ""
    if getattr(rep, "repair", None) is not None and rep.repair.changed:
        fixed = f"; repaired: {rep.repair.summary()}"
    elif getattr(rep, "repaired", ()):
        fixed = f"; repaired: {', '.join(rep.repaired)}"
    if getattr(rep, "also_rebuilt", ()):
        fixed += f"; the grasps for {', '.join(rep.also_rebuilt)} rebuilt with it"
    why = " (one of its parts was rebuilt)" if getattr(rep, "carried", False) else ""
    for note in getattr(rep, "contacts", ()):
        fixed += f"; {note}"
    return f"{label}: {rep.status}{why}: {counts} in {rep.seconds:.2f} s{fixed}"


@click.command("build")
@click.argument("meshes", nargs=-1, type=click.Path(dir_okay=False))
@click.option(
    "--name", "names", multiple=True, help="Part name (once per mesh; default: file stem)."
)
@db_option
@click.option(
    "--mu", type=float, default=None, help=f"Friction coefficient [default {tol.FRICTION_MU:g}]."
)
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
@click.option(
    "--samples",
    type=int,
    default=None,
    help=f"Surface samples per part [default {tol.GRASP_SAMPLES}].",
)
@click.option(
    "--max-repair",
    "max_repair",
    type=float,
    default=None,
    metavar="MM",
    help="Accept a mesh repair that moves the surface by up to MM millimetres (Hausdorff) "
    f"[default: {tol.REPAIR_MAX_DISTANCE_REL * 100:g} % of the part's bounding-box diagonal].",
)
@click.option("--force", is_flag=True, help="Rebuild parts and pairs that are unchanged.")
@click.option(
    "--task",
    "tasks",
    type=click.Path(dir_okay=False),
    multiple=True,
    help="Build what this task needs for its robot's gripper: its parts and their pair, or "
    "for a graspdb-task/2 task its disassembly graph (repeatable).",
)
@click.option(
    "--pairs",
    "pairs_file",
    type=click.Path(dir_okay=False),
    default=None,
    help="Build a catalogue: the parts and pairs of this graspdb-pairs/1 file.",
)
@click.option(
    "--workers",
    type=int,
    default=None,
    help="Build on a local Dask cluster of N worker processes.",
)
@click.option(
    "--jobs",
    type=int,
    default=None,
    metavar="N",
    help="Build up to N parts at once on forked processes of this machine; 1: one after "
    "another, in this process [default: one a CPU, at most one a part].",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="tcp://HOST:PORT",
    help="Build on a running Dask cluster (its scheduler's address, or a scheduler file).",
)
@click.option(
    "--gripper",
    "gripper",
    default=None,
    metavar="NAME",
    help="The gripper to build grasps for (graspdb/grippers/gripper_data/NAME.toml) "
    "[default: panda_hand; with --task, the task's robot's].",
)
@click.option(
    "--part",
    "stored",
    multiple=True,
    metavar="NAME",
    help="A stored part to build (its stored mesh), e.g. for another --gripper.",
)
@json_option
def build_cmd(
    meshes,
    names,
    db,
    mu,
    seed,
    scale,
    samples,
    max_repair,
    force,
    tasks,
    pairs_file,
    workers,
    jobs,
    scheduler,
    gripper,
    stored,
    as_json,
) -> None:
    """Build force-closure grasps and stable placements for each MESH.

    With --task TASK.toml (repeatable): build the tasks' parts (named by their file
    stems) and the assembly candidates of each task's pair at its relative pose
    (graspdb-task/1), or the assembly's stances and disassembly graph (graspdb-task/2).
    With --pairs FILE.toml: build every part and pair the file lists (docs/cluster-builds.md: "Pairs
    files"). A part holds grasps for each gripper it was built for: --gripper adds that
    gripper's and keeps the others'; --part NAME builds a stored part from its stored
    mesh. With --task, the grasps are for the task's robot's gripper. Unchanged parts
    and pairs are skipped; a rebuilt part's stored pairs are rebuilt with it.
    Parts are computed on forked processes of this machine (--jobs N), or on a Dask
    cluster with --workers N or --scheduler ADDRESS; only this process writes the
    database, the same rows in every case.
    """
    # Imported here: the builder's dependencies (coacd, scipy, coal) load only when used.
    from graspdb.build.builder import build
    from graspdb.build.catalogue import load_catalogue
    from graspdb.build.localpool import open_executor
    from graspdb.build.partrows import BuildParams
    from graspdb.build.partsource import load_parts, stored_parts
    from graspdb.grippers.gripper import DEFAULT_GRIPPER, load_gripper
    from graspdb.parts.task import load_task
    from graspdb.store import Database
    from planner.robot.build import build_for_tasks

    if stored and (meshes or names or scale != 1.0 or tasks or pairs_file is not None):
        raise click.UsageError("--part builds stored parts: give no MESH, --task, --pairs, "
                               "--name or --scale")  # fmt: skip
    modes = sum([bool(meshes), bool(tasks), pairs_file is not None, bool(stored)])
    if modes > 1:
        raise click.UsageError("give MESH files, --task or --pairs: one of them")
    if (tasks or pairs_file) and (names or scale != 1.0):
        raise click.UsageError("--name and --scale are for MESH files (a pairs file has its own)")
    if modes == 0:
        raise click.UsageError(
            "give at least one MESH (or --part NAME, --task TASK.toml, --pairs FILE.toml)"
        )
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
    out = _Output(as_json)
    # Inputs are read and validated first, then the cluster is reached: a bad input or an
    # unreachable scheduler leaves the database as it was.
    read = [load_task(t) for t in tasks]
    hand = None if tasks else load_gripper(gripper or DEFAULT_GRIPPER)
    if meshes:
        names_ = list(names) if names else None
        parts, pairs = load_parts(list(meshes), names_, scale=scale, max_repair=max_m), []
    elif pairs_file is not None:
        cat = load_catalogue(pairs_file, max_repair=max_m)
        parts, pairs = cat.parts, cat.pairs
    if stored:  # no database to create: the parts must be in it
        with Database(db) as database:
            parts, pairs = stored_parts(database, list(stored)), []
    with open_executor(workers, scheduler, out.stages, jobs) as executor:
        with Database(db, create=True) as database:
            try:
                if tasks:
                    build_for_tasks(
                        database,
                        read,
                        params,
                        gripper=gripper,
                        force=force,
                        executor=executor,
                        on_plan=out.on_plan,
                        on_report=out.on_report,
                        max_repair=max_m,
                    )
                else:
                    build(
                        database,
                        parts,
                        pairs,
                        params,
                        gripper=hand,
                        force=force,
                        executor=executor,
                        on_plan=out.on_plan,
                        on_report=out.on_report,
                    )
            finally:
                out.close()


COMMANDS = [build_cmd]
