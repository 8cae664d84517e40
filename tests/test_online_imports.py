"""``graspdb plan`` as a process loads only what the online path uses (issue 25): its
installed packages are the floor's (numpy, pinocchio, coal), OMPL, ruckig and click;
no SQLAlchemy (the store's reads go through sqlite3), FastAPI, Dask, trimesh or
importlib.metadata; nor numpy.ma (np.unique loads it), the store's write-side records
(graspdb.store.rows), the linkage kind of gripper (the Panda's hand is the parallel
kind), the N-part sequence planner, screw joints and their moves, or the build's pair
parameters. The import set is asserted, not the time (bench/bench_floor.py measures that)."""

from __future__ import annotations

import importlib
import json
import shutil
import subprocess
import sys

from conftest import ROOT, TASKS, TEST_DB

# Run the command in a fresh interpreter, then report what it imported.
PROBE = """
import json, sys, sysconfig
from cli.main import cli
try:
    cli(sys.argv[1:], prog_name="graspdb")
    rc = 0
except SystemExit as exc:
    rc = exc.code
site = (sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"])
installed = sorted(
    {n.split(".")[0] for n, m in list(sys.modules.items())
     if (getattr(m, "__file__", None) or "").startswith(site)}
)
print(json.dumps({"rc": rc, "modules": sorted(sys.modules), "installed": installed}))
"""

# Installed packages the plan command may load: the floor, the planner's libraries, the
# CLI's, and the site hooks every interpreter of this environment loads.
ALLOWED = {"numpy", "pinocchio", "coal", "ompl", "ruckig", "click", "cmeel_pth", "_distutils_hack"}
NEVER = (
    "sqlalchemy",
    "alembic",
    "fastapi",
    "starlette",
    "uvicorn",
    "pydantic",
    "dask",
    "distributed",
    "trimesh",
    "scipy",
    "mujoco",
    "matplotlib",
    "httpx",
    "importlib.metadata",
    "numpy.ma",  # np.unique loads it; the online path's uniques are sort-based
    "graspdb.store.models",  # the ORM's mapped classes
    "graspdb.store.rows",  # what the builder writes
    # what only a format-2 task, a threaded part or the in-place rescue needs
    "planner.assembly.sequence",
    "planner.assembly.sequence_plan",
    "planner.query.sequence_problem",
    "graspdb.sequences",
    "planner.assembly.screw_steps",
    "planner.world.screw_moves",
    "planner.timing.dense",
    "graspdb.parts.screw",
    "graspdb.pairs",  # the build's pair parameters (AssemblyParams)
    # the linkage kind of gripper (the Gen3's 2F-85): not for the Panda's Franka Hand
    "graspdb.grippers.linkage",
    "graspdb.grippers.linkage_sweep",
    "graspdb.grippers.linkage_urdf",
    # the other commands' modules and what they load (cli.main imports a command's
    # module only when the command is asked for)
    "cli.build",
    "cli.db",
    "cli.export",
    "cli.serve",
    "cli.show",
    "cli.simulate",
    "cli.token",
    "cli.view",
    "planner.service",
    "planner.viz",
    "planner.sim",
)


def _probe(tmp_path, *args: str) -> dict:
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *args, "--db", str(db)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.splitlines()[-1])


def test_plan_loads_only_what_the_online_path_uses(tmp_path, check_plan):
    plan = tmp_path / "paper.json"
    got = _probe(tmp_path, "plan", str(TASKS / "paper.toml"), "--out", str(plan))
    assert got["rc"] == 0  # a plan was found: the whole online path ran
    report = check_plan(plan)
    assert report["exit"] == 0, report
    installed = {m for m in got["installed"] if not m.startswith("__editable__")}
    assert installed <= ALLOWED, f"plan loaded {sorted(installed - ALLOWED)}"
    assert {"numpy", "pinocchio", "coal", "ompl"} <= installed
    loaded = set(got["modules"])
    assert not [m for m in NEVER if m in loaded]
    assert {"graspdb.store.reads", "planner.assembly.search", "sqlite3"} <= loaded


def test_store_names_resolve_lazily():
    """``from graspdb.store import X`` gives the module's own object, and only the
    modules that define what was asked for are imported."""
    code = (
        "import sys\n"
        "from graspdb.store import Database, CandidateRow, reads\n"
        "import graspdb.store.db as d, graspdb.store.records as r\n"
        "assert Database is d.Database and CandidateRow is r.CandidateRow\n"
        "assert 'sqlalchemy' not in sys.modules, 'sqlalchemy'\n"
        "assert 'graspdb.store.rows' not in sys.modules, 'rows'\n"
        "from graspdb.store import write_part, __all__\n"
        "assert 'sqlalchemy' in sys.modules and 'write_part' in __all__\n"
        "from graspdb.store import PartRows\n"
        "import graspdb.store.rows as w\n"
        "assert PartRows is w.PartRows\n"
        "import graspdb.store as s\n"
        "try:\n"
        "    s.no_such_name\n"
        "except AttributeError as exc:\n"
        "    assert 'no_such_name' in str(exc)\n"
        "else:\n"
        "    raise AssertionError('no AttributeError')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]


def test_every_command_is_in_the_lazy_table():
    """cli.main.COMMAND_MODULES names each command's module: every module's COMMANDS are
    exactly the names the table gives it, and ``graspdb --help`` lists them all."""
    from click.testing import CliRunner

    from cli.main import COMMAND_MODULES, cli

    for mod in set(COMMAND_MODULES.values()):
        names = {c.name for c in importlib.import_module(mod).COMMANDS}
        assert names == {n for n, m in COMMAND_MODULES.items() if m == mod}, mod
    out = CliRunner().invoke(cli, ["--help"]).output
    listed = [ln.split()[0] for ln in out.split("Commands:")[1].splitlines() if ln.strip()]
    assert listed == sorted(COMMAND_MODULES)
    assert CliRunner().invoke(cli, ["no-such-command"]).exit_code == 2


def test_plan_json_text_is_the_same_document():
    """The plan's JSON text (rows of numbers on a line, written by json's C encoder)
    reads back as the very document, for every shape a plan holds."""
    from cli.output import json_text

    cases = [
        {},
        [],
        [[]],
        [[], [1, 2.5]],
        {"a": [], "b": {}, "c": None, "d": True},
        [{"a": 1}, 2, "x"],
        [1, {"a": [1, 2]}],
        [[1, "], ["], [2]],  # a string that looks like a row break: not a row of numbers
        [[True, 1.0], [False, -0.0]],
        [[None, 1], [], [2.5]],
        [[[1]], 2],  # a row of a list and a scalar: one "[" a row on average, not rows
        [[1, 2], [[3]]],
        [[1, {"a": 1}], [2]],
        [[1, "a"], [2]],
        {"m": [[1e-300, -2.0, 3], [4, 5, 6]], "s": 'q\n"', "t": [[[1, 2]], [[3]]]},
    ]
    for doc in cases:
        assert json.loads(json_text(doc)) == doc, doc
    text = json_text({"path": [[0.1, 0.2], [0.3, 0.4]]})
    assert text.splitlines() == ["{", ' "path": [', "  [0.1, 0.2],", "  [0.3, 0.4]", " ]", "}"]


def test_a_gripper_kind_is_imported_when_a_record_of_it_is_read():
    """The linkage kind's modules are not imported until a linkage record is read; then
    ``Gripper.from_dict`` imports them and gives the same gripper."""
    from graspdb.grippers.gripper import load_gripper

    record = load_gripper("robotiq_2f85").to_dict()
    code = (
        "import json, sys\n"
        "from graspdb.grippers.gripper_record import Gripper\n"
        "from planner.query import problem\n"  # the online path's modules
        "assert 'graspdb.grippers.linkage' not in sys.modules\n"
        "g = Gripper.from_dict(json.load(sys.stdin))\n"
        "assert 'graspdb.grippers.linkage' in sys.modules\n"
        "print(type(g).__name__, g.digest())\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        input=json.dumps(record),
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["LinkageGripper", load_gripper("robotiq_2f85").digest()]


def test_a_threaded_task_loads_the_screw_module_when_read():
    """The screw joints' module is imported by a task that has a threaded part, and only
    then: the paper task's read does not load it, the bolt task's gives its screw."""
    code = (
        "import sys\n"
        "from graspdb.parts.task import load_task\n"
        "assert load_task('assets/tasks/paper.toml').screws == {}\n"
        "assert 'graspdb.parts.screw' not in sys.modules\n"
        "task = load_task('assets/tasks/bolt.toml')\n"
        "assert 'graspdb.parts.screw' in sys.modules\n"
        "print(sorted(task.screws), type(task.screws['bolt']).__name__)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["['bolt']", "Screw"]


def test_the_plan_process_answers_in_full_before_it_ends(tmp_path, check_plan):
    """``python -m cli plan`` (cli.main.main, which ends a query's process without the
    interpreter's teardown) writes the whole plan, to --out and to stdout, and exits
    with the plan's status; a bad task is one line on stderr and exit 2 as before."""
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    out = tmp_path / "paper.json"
    cmd = [sys.executable, "-m", "cli", "plan", str(TASKS / "paper.toml"), "--db", str(db)]
    done = subprocess.run(
        [*cmd, "--out", str(out), "--json"], cwd=ROOT, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout) == json.loads(out.read_text())
    assert out.read_text() == done.stdout  # the file as printed, to the last byte
    assert check_plan(out)["exit"] == 0
    bad = subprocess.run(
        [*cmd[:4], str(tmp_path / "missing.toml"), *cmd[5:]],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.count("\n") == 1 and "missing.toml" in bad.stderr
