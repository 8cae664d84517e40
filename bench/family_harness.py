"""Build, plan and check generated task families (``assets/families.py``); classify, time.

Each task is built (its parts, pair or disassembly graph, for its robot's gripper) into
one database and planned, in this process through the library functions the CLI calls
(``planner.robot.build.build_for_task``, then ``planner.plan`` for either format) or, with
``cli=True``, by ``python -m cli build --task`` and ``python -m cli plan`` (the exit codes: 0
found, 1 infeasible, 2 refused, 3 not found within the limits). Every found plan goes through
../shared/tools/check-plan --require-timed --json. The results (``RESULTS``):

- ``found_valid`` / ``found_invalid``: found, and check-plan's verdict (invalid: a defect);
- ``found_unchecked``: found, but check-plan gave no verdict within CHECK_TIMEOUT;
- ``infeasible_complete``: not found, the search says it is complete (a proof);
- ``not_found``: not found within the limits (``search.complete`` false or missing, exit 3);
- ``refused_build`` / ``refused_plan``: a one-line graspdb error (exit 1 or 2);
- ``build_error`` / ``plan_error``: anything else (a traceback: a defect).

``table`` prints the rates per family and overall against issue 21's targets.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import statistics
import subprocess
import sys
import time
import traceback
from collections import Counter
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from assets.families import FamilyTask
from graspdb.errors import GraspdbError

ROOT = Path(__file__).resolve().parents[1]
CHECK = ROOT.parent / "shared" / "tools" / "check-plan"
RESULTS = (
    "found_valid",
    "found_invalid",
    "found_unchecked",
    "infeasible_complete",
    "not_found",
    "refused_build",
    "refused_plan",
    "build_error",
    "plan_error",
)
TARGET_FOUND = 0.9  # issue 21: found and valid among the feasible ones
CHECK_TIMEOUT = 1800  # [s] wall-clock for one check-plan run (its coacd loop can take long)


@dataclass
class Outcome:
    """One task's result. ``detail``: the first cause, the error or the violations;
    ``complete``: the plan's ``search.complete`` (None where missing or not planned)."""

    task: FamilyTask
    result: str
    detail: str = ""
    build_s: float = float("nan")
    plan_s: float = float("nan")
    build_cpu: float = float("nan")  # [s] CPU of this process (or of the CLI child)
    plan_cpu: float = float("nan")
    complete: bool | None = None
    plan_path: Path | None = None
    causes: list = field(default_factory=list)
    pending: Future | None = None  # check-plan running beside the next task

    def settle(self) -> Outcome:
        """Wait for check-plan, if it runs, and take its verdict."""
        if self.pending is not None:
            valid, self.detail = self.pending.result()
            verdict = {True: "found_valid", False: "found_invalid", None: "found_unchecked"}
            self.result, self.pending = verdict[valid], None
        return self


def check_plan(path: Path) -> tuple[bool | None, str]:
    """check-plan --require-timed --json on a plan file: (valid, the violations in short);
    (None, why) when it gave no verdict within CHECK_TIMEOUT."""
    try:
        proc = subprocess.run(
            [str(CHECK), str(path), "--require-timed", "--json"],
            capture_output=True,
            text=True,
            timeout=CHECK_TIMEOUT,
        )
    except subprocess.TimeoutExpired:
        return None, f"check-plan gave no verdict within {CHECK_TIMEOUT} s"
    try:
        rep = json.loads(proc.stdout)
    except ValueError:
        return False, f"check-plan exit {proc.returncode}: {(proc.stdout + proc.stderr)[-500:]}"
    ok = proc.returncode == 0 and bool(rep.get("valid"))
    return ok, "" if ok else json.dumps(rep.get("violations", rep))[:800]


def _causes(doc: dict) -> list[str]:
    out = []
    for c in doc.get("search", {}).get("causes", [])[:3]:
        part = c.get("part")
        out.append(f"{part + ': ' if part else ''}{c.get('cause')}")
    return out


def _classify_plan(doc: dict, path: Path, out: Outcome, checker) -> None:
    path.write_text(json.dumps(doc))
    out.plan_path = path
    if doc.get("status") == "found":
        out.result, out.detail = "found_valid", "not checked"
        if checker is not None:  # an executor: the check runs while the next task plans
            out.result, out.pending = "found_checking", checker.submit(check_plan, path)
        return
    out.complete = doc.get("search", {}).get("complete")
    out.causes = _causes(doc)
    out.result = "infeasible_complete" if out.complete is True else "not_found"
    out.detail = "; ".join(out.causes) or "no cause given"


def run_in_process(db, ft: FamilyTask, options, tmp: Path, checker=None) -> Outcome:
    """Build, plan and check one task with the library (``db`` an open Database;
    ``checker`` an executor for check-plan, None: no check; ``Outcome.settle`` waits)."""
    import planner
    from graspdb.parts.task import load_task
    from planner.robot.build import build_for_task

    out = Outcome(ft, "build_error")
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        task = load_task(ft.path)
        build_for_task(db, task)
    except GraspdbError as exc:
        out.result, out.detail = "refused_build", f"{type(exc).__name__}: {exc}"[:600]
        return out
    except Exception:
        out.detail = traceback.format_exc(limit=3)[-800:]
        return out
    finally:
        out.build_s, out.build_cpu = time.perf_counter() - t0, time.process_time() - c0
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        doc = planner.plan(db, task, options).document
    except GraspdbError as exc:
        out.result, out.detail = "refused_plan", f"{type(exc).__name__}: {exc}"[:600]
        return out
    except Exception:
        out.result, out.detail = "plan_error", traceback.format_exc(limit=3)[-800:]
        return out
    finally:
        out.plan_s, out.plan_cpu = time.perf_counter() - t0, time.process_time() - c0
    _classify_plan(doc, tmp / f"{ft.name}.plan.json", out, checker)
    return out


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _cli(*args, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "cli", *map(str, args)],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def run_cli(db_path: Path, ft: FamilyTask, options, tmp: Path, checker=None) -> Outcome:
    """Build, plan and check one task with ``python -m cli`` (the exit codes)."""
    out = Outcome(ft, "build_error")
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = _cli("build", "--task", ft.path, "--db", db_path, timeout=3600)
    out.build_s, out.build_cpu = time.perf_counter() - t0, _children_cpu() - c0
    last = (proc.stderr.strip().splitlines() or [""])[-1]
    if proc.returncode in (1, 2) and "Traceback" not in proc.stderr:
        out.result, out.detail = "refused_build", (last or proc.stdout[-300:])[:600]
        return out
    if proc.returncode != 0:
        out.detail = f"exit {proc.returncode}: {proc.stderr[-800:]}"
        return out
    plan = tmp / f"{ft.name}.plan.json"
    args = ["plan", ft.path, "--db", db_path, "--out", plan, "--seed", options.seed]
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = _cli(*args, "--time-limit", options.time_limit, timeout=options.time_limit * 4 + 600)
    out.plan_s, out.plan_cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode in (0, 1, 3) and plan.exists():
        _classify_plan(json.loads(plan.read_text()), plan, out, checker)
        if proc.returncode == 3 and out.result == "infeasible_complete":  # exit 3 says it is not
            out.result = "not_found"
        return out
    last = (proc.stderr.strip().splitlines() or [""])[-1]
    if proc.returncode == 2 and "Traceback" not in proc.stderr:
        out.result, out.detail = "refused_plan", last[:600]
    else:
        out.result, out.detail = "plan_error", f"exit {proc.returncode}: {proc.stderr[-800:]}"
    return out


def run_tasks(
    tasks, db_path: Path, options, tmp: Path, *, check=True, cli=False, log=None, checked=None
):
    """Every task built into the database at ``db_path`` (created), planned and checked;
    the outcomes in order. ``log``: called with each outcome as it is planned; ``checked``:
    with each found one and check-plan's (valid, violations) as the check ends. check-plan
    runs in a subprocess beside the next task (one at a time: a second core's work)."""
    from graspdb.store import Database

    outcomes = []
    with ThreadPoolExecutor(max_workers=1) as pool, contextlib.ExitStack() as stack:
        checker = pool if check else None
        db = None if cli else stack.enter_context(Database(db_path, create=True))
        for ft in tasks:
            if cli:
                outcomes.append(run_cli(db_path, ft, options, tmp, checker))
            else:
                outcomes.append(run_in_process(db, ft, options, tmp, checker))
            log and log(outcomes[-1])
            o = outcomes[-1]
            if checked is not None and o.pending is not None:
                o.pending.add_done_callback(lambda f, o=o: checked(o, f.result()))
        return [o.settle() for o in outcomes]


def counts(outcomes) -> dict:
    """Counts of each result, the feasible ones, their found rate and the false proofs
    (a complete "infeasible" on a task feasible by construction)."""
    c = Counter(o.result for o in outcomes)
    feas = [o for o in outcomes if o.task.feasible]
    found = sum(o.result == "found_valid" for o in feas)
    return dict(
        {r: c.get(r, 0) for r in RESULTS},
        n=len(outcomes),
        feasible=len(feas),
        found_feasible=found,
        rate=found / len(feas) if feas else float("nan"),
        false_proofs=sum(o.result == "infeasible_complete" for o in feas),
        errors=c.get("build_error", 0) + c.get("plan_error", 0),
    )


def _median(xs) -> float:
    xs = [x for x in xs if x == x]
    return statistics.median(xs) if xs else float("nan")


def table(outcomes) -> str:
    """The rates per family, per robot and overall, the targets, and every task not found
    and valid (its robot, variant, the features it is expected to need, the cause)."""
    cols = ("n", "feas", "valid", "INVAL", "unchk", "inf.c", "notfd", "ref.b", "ref.p", "ERR")
    head = f"{'family':18s} " + " ".join(f"{c:>5s}" for c in cols)
    lines = [head + f" {'found/feas':>10s} {'build s (cpu)':>14s} {'plan s (cpu)':>13s}"]
    fams = list(dict.fromkeys(o.task.family for o in outcomes))
    robots = sorted({o.task.robot for o in outcomes})
    for fam in [*fams, *robots, "all"]:
        group = [o for o in outcomes if fam in ("all", o.task.family, o.task.robot)]
        k = counts(group)
        vals = (k["n"], k["feasible"], k["found_valid"], k["found_invalid"], k["found_unchecked"])
        vals += (k["infeasible_complete"], k["not_found"], k["refused_build"])
        vals += (k["refused_plan"], k["errors"])
        rate = f"{100 * k['rate']:.0f} %" if k["feasible"] else "-"
        lines.append(
            f"{fam:18s} "
            + " ".join(f"{v:5d}" for v in vals)
            + f" {rate:>10s} {_median(o.build_s for o in group):7.1f}"
            + f" ({_median(o.build_cpu for o in group):5.1f})"
            + f" {_median(o.plan_s for o in group):6.1f}"
            + f" ({_median(o.plan_cpu for o in group):5.1f})"
        )
    k = counts(outcomes)
    lines.append(
        f"targets: found among feasible {100 * k['rate']:.0f} % (>= {100 * TARGET_FOUND:.0f} %), "
        f"invalid {k['found_invalid']} (0), build/plan errors {k['errors']} (0), complete "
        f"'infeasible' on a feasible task {k['false_proofs']} (0)"
    )
    lines.append(
        "(times: medians [s], wall (CPU of the building or planning process); build: the "
        "task's parts and pair or graph, cold; plan: without check-plan)"
    )
    misses = [o for o in outcomes if o.result != "found_valid"]
    if misses:
        lines.append("not found, refused or wrong:")
    for o in misses:
        t = o.task
        tag = "feasible" if t.feasible else "infeasible by construction"
        needs = ",".join(t.needs) or "-"
        comp = "" if o.complete is None else f" complete={str(o.complete).lower()}"
        lines.append(f"  {t.name} [{t.robot}; {t.variant}; {tag}; needs {needs}] {o.result}{comp}:")
        lines.append(f"      {o.detail.strip().splitlines()[-1] if o.detail.strip() else '-'}")
    return "\n".join(lines)


def blockers(outcomes) -> str:
    """Per expected feature (``needs``), how many feasible tasks needing it were found."""
    rows = Counter()
    hits = Counter()
    for o in outcomes:
        if not o.task.feasible:
            continue
        for n in o.task.needs or ["none"]:
            rows[n] += 1
            hits[n] += o.result == "found_valid"
    return "expected to need: " + ", ".join(f"{n} {hits[n]}/{rows[n]} found" for n in sorted(rows))


def by_tag(outcomes) -> str:
    """Per family, per tag of the variant (round, square, blind, through, thin, open,
    cross, cad, wide, blocks, l_frame): found and valid / feasible."""
    lines = []
    for fam in dict.fromkeys(o.task.family for o in outcomes):
        n, hit = Counter(), Counter()
        for o in outcomes:
            if o.task.family == fam and o.task.feasible:
                for tag in o.task.variant.split("-"):
                    n[tag] += 1
                    hit[tag] += o.result == "found_valid"
        if n:
            lines.append(f"  {fam}: " + ", ".join(f"{t} {hit[t]}/{n[t]}" for t in n))
    return "found/feasible by variant:\n" + "\n".join(lines)
