"""Helpers of the build tests: small generated catalogues, Dask processes on loopback,
database consistency checks."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tests.conftest import ROOT

DASK = Path(sys.executable).parent / "dask"
START_TIMEOUT = 240.0  # [s] processes importing graspdb on 2 shared cores


def box_stl(path: Path, size) -> Path:
    """A box of full extents ``size (3,)`` [m] resting on z = 0, centred in x and y."""
    sx, sy, sz = size
    trimesh.creation.box(bounds=[[-sx / 2, -sy / 2, 0.0], [sx / 2, sy / 2, sz]]).export(path)
    return path


def box_catalogue(folder: Path, n_boxes: int, n_pairs: int, extra: str = "") -> Path:
    """A graspdb-pairs/1 file of ``n_boxes`` boxes of distinct sizes and ``n_pairs`` pairs,
    box 2k + 1 standing on box 2k with 0.5 mm between them."""
    folder.mkdir(parents=True, exist_ok=True)
    lines = ['format = "graspdb-pairs/1"', "", "[parts]"]
    sizes = []
    for i in range(n_boxes):
        size = (0.03 + 0.004 * i, 0.025 + 0.002 * (i % 4), 0.02 + 0.003 * (i % 5))
        box_stl(folder / f"box{i}.stl", size)
        lines.append(f'box{i} = "box{i}.stl"')
        sizes.append(size)
    for k in range(n_pairs):
        a, b = 2 * k, 2 * k + 1
        z = sizes[a][2] + 0.0005
        lines += [
            "",
            "[[pairs]]",
            f'a = "box{a}"',
            f'b = "box{b}"',
            f"relative = {{ xyz = [0.0, 0.0, {z}], rpy = [0.0, 0.0, 0.0] }}",
        ]
    path = folder / "pairs.toml"
    path.write_text("\n".join(lines) + "\n" + extra)
    return path


def cli(*args, **kw) -> subprocess.CompletedProcess:
    """``python -m cli ARGS`` in a subprocess (the worktree's code)."""
    return subprocess.run(
        [sys.executable, "-m", "cli", *map(str, args)],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=kw.pop("timeout", 900),
        **kw,
    )


def json_lines(text: str) -> list[dict]:
    return [json.loads(ln) for ln in text.splitlines() if ln.startswith("{")]


def _check_positions(blob: bytes, n: int, n_set: int) -> None:
    """A packed grasp list (store.arrays.pack_positions): n unique ascending positions in
    a set of n_set grasps."""
    pos = np.frombuffer(blob, dtype="<i4")
    assert len(pos) == n and np.all(np.diff(pos) > 0)
    assert n == 0 or (pos[0] >= 0 and pos[-1] < n_set)


def check_consistent(db: Path) -> dict[str, int]:
    """Integrity and foreign keys clean, every stored part and pair whole; row counts."""
    with sqlite3.connect(db) as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert conn.execute("PRAGMA foreign_key_check").fetchall() == []
        for sid, n_g in conn.execute("SELECT id, n_grasps FROM grasp_sets"):
            got = conn.execute("SELECT count(*) FROM grasps WHERE grasp_set_id=?", (sid,))
            assert got.fetchone()[0] == n_g
        for pid, n_p in conn.execute("SELECT id, n_placements FROM parts"):
            sets = conn.execute("SELECT count(*) FROM grasp_sets WHERE part_id=?", (pid,))
            assert sets.fetchone()[0] >= 1  # a part is stored with the grasps it was built for
            assert (
                conn.execute("SELECT count(*) FROM placements WHERE part_id=?", (pid,)).fetchone()[
                    0
                ]
                == n_p
            )
        # One packed grasp list per (placement, grasp set of its part), each whole and
        # naming grasps of its set.
        pairs = conn.execute(
            "SELECT count(*) FROM placements pl JOIN grasp_sets s ON s.part_id = pl.part_id"
        ).fetchone()[0]
        assert conn.execute("SELECT count(*) FROM placement_grasps").fetchone()[0] == pairs
        lists = conn.execute(
            "SELECT l.n_grasps, l.grasps, s.n_grasps, pl.part_id, s.part_id "
            "FROM placement_grasps l JOIN grasp_sets s ON s.id = l.grasp_set_id "
            "JOIN placements pl ON pl.id = l.placement_id"
        )
        for n, blob, n_set, part, set_part in lists:
            assert part == set_part
            _check_positions(blob, n, n_set)
        cands = conn.execute(
            "SELECT c.base, c.n_other_grasps, c.other_grasps, c.n_base_grasps, c.base_grasps, "
            "sa.n_grasps, sb.n_grasps FROM assembly_candidates c "
            "JOIN assemblies a ON a.id = c.assembly_id "
            "JOIN grasp_sets sa ON sa.part_id = a.part_a_id AND sa.gripper_id = a.gripper_id "
            "JOIN grasp_sets sb ON sb.part_id = a.part_b_id AND sb.gripper_id = a.gripper_id"
        ).fetchall()
        assert len(cands) == conn.execute("SELECT count(*) FROM assembly_candidates").fetchone()[0]
        for base, n_o, other, n_b, based, n_a, n_bb in cands:
            _check_positions(other, n_o, n_bb if base == "A" else n_a)
            _check_positions(based, n_b, n_a if base == "A" else n_bb)
        for aid, n in conn.execute("SELECT id, n_candidates FROM assemblies"):
            got = conn.execute(
                "SELECT count(*) FROM assembly_candidates WHERE assembly_id=?", (aid,)
            ).fetchone()[0]
            assert got == n
        return {
            t: conn.execute(f"SELECT count(*) FROM {t}").fetchone()[0]
            for t in ("parts", "assemblies")
        }


def readme_worker_environ() -> str:
    """The environment docs/cluster-builds.md gives ``dask worker`` processes started by hand (the
    value of DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON), as written there."""
    import re

    text = (ROOT / "docs" / "cluster-builds.md").read_text()
    found = re.search(r'DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON="(\{[^"]*\})"', text)
    assert found, "docs/cluster-builds.md: no environment for dask worker processes"
    return found.group(1)


class DaskProcesses:
    """A ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1, started and stopped
    here (``stop`` always; use in a fixture's teardown or a finally)."""

    def __init__(self, tmp: Path, scheduler_env: dict | None = None):
        self.tmp = tmp
        self.file = tmp / "scheduler.json"
        self.procs: list[subprocess.Popen] = []
        self.workers: dict[str, subprocess.Popen] = {}
        self.env = dict(os.environ, PYTHONPATH=str(ROOT))
        # Workers get the environment docs/cluster-builds.md tells users to give them.
        self.worker_env = dict(
            self.env, DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON=readme_worker_environ()
        )
        self.scheduler = self._spawn(
            "scheduler",
            [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
            # as docs/cluster-builds.md starts it: it unpickles our tasks, so it imports the builder
            + ["--preload", "graspdb.build.fanout"]
            # Its HTTP server (health, metrics) runs even without the dashboard: loopback too.
            + ["--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(self.file)],
            dict(self.env, **(scheduler_env or {})),
        )
        t_end = time.monotonic() + START_TIMEOUT
        while not (self.file.exists() and self.file.read_text().strip().endswith("}")):
            if self.scheduler.poll() is not None or time.monotonic() > t_end:
                self.stop()
                pytest.fail(f"the Dask scheduler did not start:\n{self.log('scheduler')}")
            time.sleep(0.1)
        self.address = json.loads(self.file.read_text())["address"]

    def _spawn(self, name: str, cmd: list[str], env: dict) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "wb")  # noqa: SIM115 (closed with the process)
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        self.procs.append(proc)
        return proc

    def log(self, name: str) -> str:
        p = self.tmp / f"{name}.log"
        return p.read_text(errors="replace")[-3000:] if p.exists() else ""

    def add_workers(self, n: int, *args: str) -> None:
        for _ in range(n):
            name = f"w{len(self.workers)}"
            cmd = [str(DASK), "worker", self.address, "--nthreads", "1", "--no-dashboard"]
            cmd += ["--host", "127.0.0.1", "--dashboard-address", "127.0.0.1:0"]
            cmd += [
                "--name",
                name,
                "--memory-limit",
                "0",
                "--preload",
                "graspdb.build.fanout",
                *args,
            ]
            self.workers[name] = self._spawn(name, cmd, self.worker_env)
        self.wait_for_workers(len(self.workers))

    def wait_for_workers(self, n: int) -> None:
        from distributed import Client

        with Client(self.address, timeout="60s") as c:
            try:
                c.wait_for_workers(n, timeout=START_TIMEOUT)
            except TimeoutError:
                logs = "\n".join(self.log(w) for w in self.workers)
                pytest.fail(f"{n} Dask workers did not connect:\n{logs}")

    def listening(self) -> set[str]:
        """The addresses our processes (and their children) listen on."""
        import psutil

        out = set()
        for proc in self.procs:
            if proc.poll() is not None:
                continue
            p = psutil.Process(proc.pid)
            for q in [p, *p.children(recursive=True)]:
                for c in q.net_connections(kind="tcp"):
                    if c.status == psutil.CONN_LISTEN:
                        out.add(c.laddr.ip)
        return out

    def kill(self, name: str) -> None:
        self.workers[name].send_signal(signal.SIGKILL)
        self.workers[name].wait(30)

    def stop(self) -> None:
        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)


def same_rows(a: Path, b: Path) -> None:
    """Assert two databases hold the same rows (ids and build_seconds aside)."""
    from bench.dbcontent import contents

    ca, cb = contents(a), contents(b)
    assert set(ca) == set(cb)
    for t in ca:
        assert len(ca[t]) == len(cb[t]), t
        assert ca[t] == cb[t], t


def array_equal(x, y) -> bool:
    return x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y)
