"""A sweep survives losing a machine: on a Ray cluster of two nodes (a head and a worker, each
its own `ray start` on this machine with one CPU, so the two cells run one per node), the
worker node is killed with SIGKILL mid-cell, after its cell wrote a checkpoint. The cell is
retried on the head, resumes from that checkpoint (the rows before it are kept as they were),
and its metrics equal those of the other cell, which has the same config and ran uninterrupted.

Behind the ``slow`` marker: 95-120 s on two shared cores (two nodes starting ~30 s, both cells
compiling side by side ~35 s, the head's cell then the retried one ~30 s).
"""

import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import pytest

from zone.run.files import CHECKPOINT_NAME, METRICS_NAME, MetricsLog, read_checkpoint_header
from zone.run.lock import LOCK_NAME
from zone.run.sweep import INDEX_NAME
from zone.run.train import seed_dir

# Two cells that compute the same thing (images_every changes only when pictures are drawn),
# long enough (600 updates of ~10 ms after ~15 s of set-up) that the worker's cell can be killed
# after a checkpoint and well before its end.
UPDATES = 600
SPEC = f"""
preset = "cpu"
seeds = [0]
cells = [{{algo = "dr"}}]
[overrides]
total_steps = {UPDATES * 64}
num_levels = 4
"ppo.num_steps" = 16
"maze.height" = 5
"maze.width" = 5
"maze.max_steps" = 12
"dr.num_walls" = 3
"dr.new_level_per_episode" = false
"student.lstm_size" = 8
"eval.mazes" = ["TrivialMaze"]
"eval.episodes" = 2
"eval.every" = 200
checkpoint_every = 5
tensorboard = false
[grid]
images_every = [1000, 1001]
"""
CELLS = ("dr__images_every=1000", "dr__images_every=1001")
TIMING = {"sps", "time"}
ATTEMPT = re.compile(r"zone sweep: cell (\S+) on node ([0-9a-f]+) \(.*, pid (\d+)\)")

RAY = Path(sys.executable).with_name("ray")
RAY_COMMAND = [str(RAY)] if RAY.exists() else [sys.executable, "-m", "ray.scripts.scripts"]
NODES = """
import json, sys, ray
ray.init(address=sys.argv[1], log_to_driver=False)
nodes = [{"id": n["NodeID"], "resources": n["Resources"]} for n in ray.nodes() if n["Alive"]]
print(json.dumps(nodes))
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(what: str, check, timeout: float, every: float = 0.2):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = check()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def _session(sid: int) -> list[psutil.Process]:
    """The live processes of session ``sid``: a node's, when its `ray start` ran in a session of
    its own (the Ray workers are each in a process group of their own, but in that session)."""
    procs = []
    for proc in psutil.process_iter():
        try:
            if os.getsid(proc.pid) == sid and proc.status() != psutil.STATUS_ZOMBIE:
                procs.append(proc)
        except (ProcessLookupError, psutil.Error):
            pass
    return procs


def _running(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _kill_node(sid: int) -> None:
    """SIGKILL to every process of a node, as when its machine is lost."""
    for _ in range(10):  # again, should one have been started while the others were killed
        procs = _session(sid)
        if not procs:
            return
        for proc in procs:
            try:
                proc.send_signal(signal.SIGKILL)
            except psutil.NoSuchProcess:
                pass
        psutil.wait_procs(procs, timeout=30)
    raise AssertionError(f"still running after SIGKILL: {_session(sid)}")


class Cluster:
    """Two Ray nodes on this machine, each started by a `ray start` in a session of its own."""

    def __init__(self, temp: Path):
        self.temp, self.address, self.nodes = temp, "", {}
        self.sessions: dict[str, int] = {}

    def start_node(self, name: str, args: list[str]) -> None:
        log = self.temp / f"{name}.log"  # a file, not a pipe: the node's processes inherit it
        with open(log, "w") as out:
            start = subprocess.Popen([*RAY_COMMAND, "start", *args, "--num-cpus=1",
                                      f"--resources={json.dumps({name: 1})}",
                                      "--disable-usage-stats"],
                                     stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        self.sessions[name] = start.pid
        try:
            start.wait(timeout=120)
        finally:
            if start.poll() is None:
                start.kill()
        assert start.returncode == 0, f"ray start ({name}) failed:\n{log.read_text()[-2000:]}"

    def alive_nodes(self) -> dict[str, str]:
        """{"head" | "worker": node id} of the nodes alive in the cluster."""
        done = subprocess.run([sys.executable, "-c", NODES, self.address], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0, done.stderr[-2000:]
        nodes = json.loads(done.stdout.strip().splitlines()[-1])
        return {name: n["id"] for n in nodes for name in ("head", "worker")
                if name in n["resources"]}

    def worker_lines(self, stream: str) -> list[str]:
        """The lines the Ray workers of both nodes (which share a session folder here) wrote to
        ``stream`` ("out" or "err")."""
        return [line for log in sorted(self.temp.glob(f"session_latest/logs/worker-*.{stream}"))
                for line in log.read_text(errors="replace").splitlines()]

    def attempts(self) -> list[tuple[str, str, str]]:
        """(cell, node, pid) of every attempt at a cell, as _cell_task logs it."""
        return [m.groups() for line in self.worker_lines("out") if (m := ATTEMPT.search(line))]

    def stop(self) -> None:
        for sid in self.sessions.values():
            _kill_node(sid)
        # Anything of this cluster that left its session (none seen so far): only ours, by
        # the temp dir in its command line.
        for proc in psutil.process_iter():
            try:
                if str(self.temp) in " ".join(proc.cmdline()):
                    proc.kill()
            except psutil.Error:
                pass


@pytest.fixture
def two_nodes(monkeypatch):
    # Ray's socket paths must stay under 107 bytes: a short temp folder, not pytest's.
    temp = Path(tempfile.mkdtemp(prefix="zrnl"))
    monkeypatch.setenv("RAY_AUTH_TOKEN", secrets.token_hex(32))
    cluster = Cluster(temp)
    port = _free_port()
    cluster.address = f"127.0.0.1:{port}"
    try:
        cluster.start_node("head", ["--head", f"--port={port}", "--include-dashboard=false",
                                    f"--temp-dir={temp}"])
        cluster.start_node("worker", [f"--address={cluster.address}"])
        cluster.nodes = _wait("both nodes to join",
                              lambda: len(nodes := cluster.alive_nodes()) == 2 and nodes,
                              timeout=120, every=1)
        yield cluster
    finally:
        cluster.stop()
        shutil.rmtree(temp, ignore_errors=True)


def _rows(out: Path, cell: str) -> list[dict]:
    return MetricsLog(seed_dir(out / cell, 0) / METRICS_NAME).read()


def _untimed(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if k not in TIMING} for row in rows]


@pytest.mark.slow
def test_a_sweep_survives_losing_a_node_mid_cell(tmp_path, two_nodes):
    (tmp_path / "spec.toml").write_text(SPEC)
    out = tmp_path / "out"
    with open(tmp_path / "sweep.log", "w") as sweep_log:
        sweep = subprocess.Popen([sys.executable, "-m", "zone.cli", "sweep",
                                  str(tmp_path / "spec.toml"), "--out", str(out), "--backend",
                                  "ray", "--address", two_nodes.address, "--retries", "1"],
                                 stdout=sweep_log, stderr=subprocess.STDOUT)
    try:
        head, worker = two_nodes.nodes["head"], two_nodes.nodes["worker"]

        def on_worker():
            assert sweep.poll() is None, (tmp_path / "sweep.log").read_text()[-3000:]
            found = [(cell, int(pid)) for cell, node, pid in two_nodes.attempts()
                     if node == worker]
            return found[0] if found else None

        killed, pid = _wait("a cell to start on the worker node", on_worker, timeout=300)
        (other,) = set(CELLS) - {killed}
        run = seed_dir(out / killed, 0)

        def checkpointed():
            assert sweep.poll() is None, (tmp_path / "sweep.log").read_text()[-3000:]
            return (run / CHECKPOINT_NAME).exists() and len(_rows(out, killed)) >= 10

        _wait(f"{killed} to checkpoint on the worker", checkpointed, timeout=300, every=0.05)
        _kill_node(two_nodes.sessions["worker"])
        assert not _running(pid), "the cell's process outlived its node"
        at_kill = (run / METRICS_NAME).read_bytes().splitlines()
        resumed_from = read_checkpoint_header(run / CHECKPOINT_NAME)[0]["update"]
        assert 5 <= resumed_from <= len(at_kill) < UPDATES, "not killed mid-cell"
        sweep.wait(timeout=600)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
    log = (tmp_path / "sweep.log").read_text()
    assert sweep.returncode == 0, log[-3000:]
    assert "2 of 2 cells done" in log
    index = json.loads((out / INDEX_NAME).read_text())
    assert [(c["name"], c["state"]) for c in index["cells"]] == [(c, "done") for c in CELLS]

    # The killed cell ran again on the head; the head's own cell ran once, uninterrupted.
    attempts = two_nodes.attempts()
    runs = {cell: [node for c, node, _ in attempts if c == cell] for cell in CELLS}
    assert sorted(runs[killed]) == sorted([worker, head]), (killed, worker, head, runs)
    assert runs[other] == [head], (killed, worker, head, runs)
    # The retry found the lock the killed process held and took it over.
    assert any("taking over" in line and str(run / LOCK_NAME) in line and f"PID {pid} " in line
               for line in two_nodes.worker_lines("err")), two_nodes.worker_lines("err")
    # It resumed: the rows up to its checkpoint are those written before the kill, byte for byte.
    after = (run / METRICS_NAME).read_bytes().splitlines()
    assert after[:resumed_from] == at_kill[:resumed_from]
    # And it ends where an uninterrupted run of the same config ends, update for update.
    resumed, uninterrupted = _untimed(_rows(out, killed)), _untimed(_rows(out, other))
    assert [r["update"] for r in resumed] == list(range(1, UPDATES + 1))
    assert resumed == uninterrupted
