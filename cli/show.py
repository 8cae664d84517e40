"""``graspdb parts`` and ``graspdb show``: what the database holds."""

from __future__ import annotations

import json

import click

from cli.options import db_option, json_option
from cli.output import echo_json, table


@click.command("parts")
@db_option
@json_option
def parts_cmd(db, as_json) -> None:
    """List the stored parts."""
    from graspdb.store import Database
    from graspdb.store.report import disassemblies_summary, pairs_summary, parts_summary

    with Database(db) as database:
        rows = parts_summary(database)
    if as_json:
        echo_json(rows)
        return
    if not rows:
        click.echo("no parts (graspdb build MESH...)")
        return
    click.echo(
        table(
            ["name", "sha256", "placements", "grasps", "build s"],
            [
                [
                    r["name"],
                    r["sha256"][:12],
                    r["placements"],
                    ", ".join(f"{g['grasps']} {g['name']}" for g in r["grippers"]) or "none",
                    round(r["build_seconds"] + sum(g["build_seconds"] for g in r["grippers"]), 3),
                ]
                for r in rows
            ],
        )
    )
    with Database(db) as database:
        pairs = pairs_summary(database)
        assemblies = disassemblies_summary(database)
    if assemblies:
        click.echo("")
        click.echo(
            table(
                ["assembly", "stances", "sub-assemblies", "removals", "build s"],
                [
                    [a["parts"], a["stances"], a["nodes"], a["removals"], a["build_seconds"]]
                    for a in assemblies
                ],
            )
        )
    if pairs:
        click.echo("")
        click.echo(
            table(
                ["pair", "gripper", "candidates", "rejected", "build s"],
                [
                    [p["pair"], p["gripper"], p["accepted"], p["rejected"], p["build_seconds"]]
                    for p in pairs
                ],
            )
        )


def repair_line(d: dict) -> str:
    """What the mesh repair did to a part, in one line."""
    r = d.get("repair")
    if r is None:
        return d["repaired"] or "not recorded (stored before graspdb kept repair reports)"
    if not r["operations"]:
        return "none (the mesh was closed and consistently wound)"
    from graspdb.parts.repair import RepairReport

    rep = RepairReport.from_json(json.dumps(r))
    return (
        f"{'; '.join(rep.operations)}; {rep.open_edges} open and {rep.nonmanifold_edges} "
        f"non-manifold edges before; Hausdorff {rep.hausdorff * 1e3:.3f} mm (added "
        f"{rep.added * 1e3:.3f}, removed {rep.removed * 1e3:.3f}, step {rep.step * 1e3:.3f}); "
        f"volume {rep.volume_before * 1e6:.2f} -> {rep.volume_after * 1e6:.2f} cm^3 "
        f"({rep.volume_change * 100:+.2f} %)"
    )


@click.command("show")
@click.argument("key")
@db_option
@json_option
@click.option(
    "--all",
    "include_all",
    is_flag=True,
    help="Every grasp and placement (with --json: full transforms).",
)
@click.option(
    "--render",
    "render_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also draw the part, a sample of its grasps and its placements to this PNG.",
)
@click.option(
    "--gripper",
    default=None,
    metavar="NAME",
    help="Whose grasps, pair candidates or disassembly graph to show [default: the "
    "first built; for a TASK.toml, its robot's gripper].",
)
def show_cmd(key, db, as_json, include_all, render_path, gripper) -> None:
    """Show a part (by name or sha256 prefix), a pair as PART_A+PART_B, or an assembly of
    more parts (its stances and disassembly graph) by its TASK.toml or as A+B+C..."""
    from graspdb.store import Database
    from graspdb.store.report import pair_detail, part_detail

    task = _assembly_task(key)
    if task is not None or key.count("+") >= 2:  # a disassembly graph is asked for
        from graspdb.store.report import disassembly_detail

        if gripper is None and task is not None:
            from planner.robot.build import task_gripper

            gripper = task_gripper(task).name
        with Database(db) as database:
            d = disassembly_detail(database, task or key, gripper)
        echo_json(d) if as_json else click.echo(disassembly_text(d))
        return
    if "+" in key:
        with Database(db) as database:
            d = pair_detail(database, key, gripper)
        if as_json:
            echo_json(d)
            return
        click.echo(
            f"{d['part_a']}+{d['part_b']}: {d['accepted']} candidates, "
            f"{d['rejected']} rejected, for {d['gripper']} "
            f"(assembled overlap {d['penetration_mm']} mm)"
        )
        click.echo(
            table(
                [
                    "#",
                    "base",
                    "placement",
                    "direction",
                    "retract mm",
                    "other grasps",
                    "base grasps",
                    "status / reason",
                ],
                [
                    [
                        c["idx"],
                        c["base"],
                        c["placement"],
                        c["direction"],
                        round(c["retract_distance"] * 1e3, 1),
                        c["other_grasps"],
                        c["base_grasps"],
                        "ok" if c["status"] == "ok" else c["reason"],
                    ]
                    for c in d["candidates"]
                ],
            )
        )
        return
    with Database(db) as database:
        d = part_detail(database, key, include_all, gripper)
        if render_path:
            from planner.viz.partview import render_part

            pic = render_part(database, key, render_path, gripper=gripper)
            click.echo(f"picture written to {pic['path']}")
    if as_json:
        echo_json(d)
        return
    click.echo(f"{d['name']}  sha256 {d['sha256'][:16]}  ({d['source']}, scale {d['scale']:g})")
    click.echo(
        f"  mesh: {d['vertices']} vertices, {d['faces']} faces, extents {d['extents']} m, "
        f"{d['convex_pieces']} convex pieces{_fidelity(d['pieces'])}"
    )
    click.echo(f"  volume {d['volume'] * 1e6:.2f} cm^3, com {d['com']} m")
    params = d["params"]
    others = [f"{g['name']} ({g['grasps']})" for g in d["grippers"] if g["name"] != d["gripper"]]
    click.echo(
        f"  built in {d['build_seconds']:.2f} s; grasps for {d['gripper']} in "
        f"{d['grasps_build_seconds'] or 0:.2f} s "
        f"(mu {params['mu']}, seed {params['seed']}, {params['n_samples']} samples)"
        + (f"; also grasps for {', '.join(others)} (--gripper)" if others else "")
    )
    click.echo(f"  repair: {repair_line(d)}")
    q = d["quality"]
    click.echo(
        f"  grasps: {d['grasps']}"
        + (f" (quality best {q['best']:.3f}, median {q['median']:.3f})" if d["grasps"] else "")
    )
    click.echo(
        table(
            ["placement", "margin mm", "grasps on table"],
            [[p["idx"], p["margin"] * 1e3, p["grasps"]] for p in d["placements"]],
        )
    )
    if include_all:
        click.echo(
            table(
                ["grasp", "width mm", "quality", "p0", "p1"],
                [
                    [
                        g["id"],
                        g["width"] * 1e3,
                        g["quality"],
                        [round(v, 4) for v in g["p0"]],
                        [round(v, 4) for v in g["p1"]],
                    ]
                    for g in d["all_grasps"]
                ],
            )
        )


def _assembly_task(key: str):
    """The graspdb-task/2 task ``key`` names (read once, here), or None for a key that is
    no task file; a graspdb-task/1 file is a usage error."""
    from pathlib import Path

    if not (key.endswith(".toml") and Path(key).is_file()):
        return None
    from graspdb.parts.task import load_task

    task = load_task(key)
    if not task.multi:
        raise click.UsageError(
            f"{key} is a graspdb-task/1 task: show its pair as PART_A+PART_B (graspdb parts "
            "lists them)"
        )
    return task


def disassembly_text(d: dict) -> str:
    """The disassembly graph for people: per stance, each sub-assembly and its removals."""
    lines = [
        f"disassembly of {', '.join(d['parts'])} ({'+'.join(d['stored'])}, key "
        f"{d['key'][:12]}), for gripper {d['gripper']}: {len(d['stances'])} stances, "
        f"{d['nodes']} sub-assemblies, {d['removals']} removals checked ({d['rejected']} "
        f"rejected), built in {d['build_seconds']:.2f} s"
    ]
    others = [g for g in d["grippers"] if g != d["gripper"]]
    if others:
        lines.append(f"also stored for {', '.join(others)} (--gripper NAME)")
    for st in d["stances"]:
        head = f"stance {st['stance']}: the assembly frame's {st['up']} up"
        if st["status"] != "ok":
            lines.append(f"{head}: rejected: {st['reason']}")
            continue
        if not st["searched"]:
            lines.append(f"{head}: not searched (the budget); bases {', '.join(st['bases'])}")
            continue
        found = "a disassembly sequence" if st["sequence"] else "NO disassembly sequence"
        srch = st.get("search") or {}
        more = " (budget reached)" if srch.get("truncated") else ""
        lines.append(
            f"{head}: bases {', '.join(st['bases'])}; {found}; {srch.get('expanded', '?')} "
            f"sub-assemblies expanded, {srch.get('checks', '?')} removals checked{more}"
        )
        rests = "; ".join(
            f"{n} on {' and '.join(on) if on else 'nothing'}" for n, on in st["rests_on"].items()
        )
        lines.append(f"  assembled, each part rests: {rests}")
        for n in st["nodes"]:
            tags = []
            if not n["stands"]:
                tags.append(f"does not stand: {n['reason']}")
            if n["base"]:
                tags.append("base")
            elif n["stands"] and not n["expanded"]:
                tags.append("not expanded")
            if n["complete"] and not n["base"]:
                tags.append("leads to a base")
            lines.append(
                f"  {{{', '.join(n['parts'])}}}" + (f"  ({'; '.join(tags)})" if tags else "")
            )
            for r in n["removals"]:
                if r["status"] == "ok":
                    dirs = ", ".join(
                        f"{x['direction']} by {x['retract_distance'] * 1e3:.0f} mm "
                        f"({x['grasps']} grasps)"
                        for x in r["directions"]
                    )
                    lines.append(f"    - {r['part']}: ok along {dirs}")
                else:
                    lines.append(f"    - {r['part']}: {r['kind']}: {r['reason']}")
    return "\n".join(lines)


def _fidelity(p: dict) -> str:
    if p.get("method") is None:
        return " (error not measured: rebuild with --force)"
    return (
        f" ({p['method']}: stick out of the mesh by {p['excess'] * 1e3:.3f} mm, "
        f"leave it uncovered by {p['deficit'] * 1e3:.3f} mm)"
    )


COMMANDS = [parts_cmd, show_cmd]
