"""The Ray engine: a study on a two-node Ray cluster on this machine, one worker killed mid-study,
gives the local engine's table bit for bit."""

from __future__ import annotations

import hashlib
import os
import signal
import textwrap
import threading
import time
from pathlib import Path

import pytest

from afismc.experiment import load_experiment
from afismc.studies import table as tbl
from afismc.studies.study import run_study

# its module fixtures are built once, on one xdist worker (make test: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("ray")

ray = pytest.importorskip("ray")

SWEEP = """
description = "a sweep for the Ray engine"
[sweep]
runs = 12
seed = 5
chunk_runs = 6
[sweep.grid]
controller = ["ismc", "afismc"]
"uncertainty.param_delta" = [0.0, 0.2]
[defaults]
duration_s = 1.0
[defaults.uncertainty]
param_spread = 0.1
noise_q_rad = 1e-5
[[cases]]
name = "T"
controller = "ismc"
"""


@pytest.fixture(scope="module")
def cluster():
    from ray.cluster_utils import Cluster

    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    c.add_node(num_cpus=1)
    ray.init(address=c.address, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        assert len([n for n in ray.nodes() if n["Alive"]]) == 2
        yield c
    finally:
        ray.shutdown()
        c.shutdown()


@pytest.mark.slow   # (make test-long; tens of seconds of Ray start-up and kills)
def test_a_killed_worker_leaves_the_table_complete_and_equal_to_the_local_one(cluster, tmp_path):
    from afismc.studies.ray_engine import RayRunner

    path = tmp_path / "raysweep.toml"
    path.write_text(textwrap.dedent(SWEEP))
    plan = load_experiment(path).study
    assert len(plan.chunks()) == 8
    pids = tmp_path / "pids"
    seen: list[int] = []
    result = {}

    def study():
        result["summary"] = run_study(plan, tmp_path / "ray", runner=RayRunner(pid_log=str(pids)))

    t = threading.Thread(target=study)
    t.start()
    deadline = time.monotonic() + 120
    while not seen and time.monotonic() < deadline:      # kill the first worker that starts a chunk
        if pids.exists() and pids.read_text().strip():
            seen.append(int(pids.read_text().split()[0]))
        time.sleep(0.05)
    assert seen, "no task started"
    os.kill(seen[0], signal.SIGKILL)
    t.join(timeout=300)
    assert not t.is_alive()
    s = result["summary"]["study"]
    assert s["engine"] == "ray" and s["chunks_run"] == 8 and s["failed"] == 0
    assert len(set(pids.read_text().split())) >= 2                  # the chunk ran again elsewhere
    run_study(plan, tmp_path / "local")
    ray_table = tbl.read(tmp_path / "ray" / "raysweep")
    assert ray_table.num_rows == plan.n_runs
    assert ray_table.equals(tbl.read(tmp_path / "local" / "raysweep"))


@pytest.mark.parametrize("address, message", [("127.0.0.1:1", "nothing answers at 127.0.0.1:1"),
                                              ("ray://no-such-host.invalid:10001", "nothing answers at no-such-host"),
                                              ("justahost", "allowed: host:port, ray://host:port, auto or local")])
def test_an_unreachable_address_is_refused_quickly_naming_it(tmp_path, address, message):
    import subprocess
    import sys

    path = tmp_path / "raysweep.toml"
    path.write_text(textwrap.dedent(SWEEP))
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "afismc.apps.cli", "run", str(path), "--engine", "ray", "--address",
                        address, "--out", str(tmp_path / "runs")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and message in r.stdout + r.stderr, r.stdout + r.stderr
    assert "Traceback" not in r.stdout + r.stderr and time.monotonic() - t0 < 60


@pytest.mark.slow   # (make test-long; tens of seconds of Ray start-up and kills)
def test_ctrl_c_under_ray_stops_with_130_and_keeps_finished_chunks(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "raysweep.toml"
    path.write_text(textwrap.dedent(SWEEP.replace("duration_s = 1.0", "duration_s = 4.0").replace("chunk_runs = 6",
                                                                                                   "chunk_runs = 2")))
    p = subprocess.Popen([sys.executable, "-m", "afismc.apps.cli", "run", str(path), "--engine", "ray", "--out",
                          str(tmp_path / "runs")], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    table = tmp_path / "runs" / "raysweep" / "table"
    t0 = time.monotonic()
    while not list(table.glob("chunk-*.parquet")):
        assert time.monotonic() - t0 < 240 and p.poll() is None, "no chunk was ever written"
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 130, out[-3000:]
    done = len(list(table.glob("chunk-*.parquet")))
    assert 1 <= done < 24                              # 48 runs in chunks of 2: it stopped early
    assert not (tmp_path / "runs" / "raysweep" / "summary.json").exists()


@pytest.mark.slow   # (make test-long; tens of seconds of Ray start-up and kills)
def test_a_users_law_runs_on_ray_workers(tmp_path):
    """Ray's workers import the user's file by its absolute path (this machine, or a shared folder)."""
    import json
    import subprocess
    import sys

    (tmp_path / "laws.py").write_text(textwrap.dedent('''
        class Damped:
            PARAMS = {"kd_nm_s_per_rad": 30.0}
            def __init__(self, params, context):
                self.kd, self.belief = params["kd_nm_s_per_rad"], context.belief
            def reset(self, batch):
                pass
            def __call__(self, q, dq, q_d, dq_d, ddq_d):
                return self.belief.gravity(q) - 200.0 * (q - q_d) - self.kd * (dq - dq_d)
        '''))
    (tmp_path / "mine.toml").write_text(textwrap.dedent(SWEEP).replace(
        'controller = ["ismc", "afismc"]', 'controller = ["ismc", "laws.py:Damped"]').replace("runs = 12", "runs = 2"))
    r = subprocess.run([sys.executable, "-m", "afismc.apps.cli", "run", "mine.toml", "--engine", "ray", "--out",
                        "runs"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    summary = json.loads((tmp_path / "runs" / "mine" / "summary.json").read_text())
    assert summary["study"]["failed"] == 0 and summary["study"]["runs"] == 8
    cells = json.loads((tmp_path / "runs" / "mine" / "study.json").read_text())["plan"]["cells"]
    assert {c["controller"] for c in cells} == {"ismc", f"{tmp_path.resolve() / 'laws.py'}:Damped"}   # any cwd


def test_a_node_that_cannot_load_the_law_is_refused_before_any_chunk(cluster, tmp_path):
    """The law's file is gone when the study starts (as on a node where it was never copied): a
    ConfigError names a node and the law, and the table has no chunk."""
    from afismc.errors import ConfigError
    from afismc.studies.ray_engine import RayRunner

    (tmp_path / "laws.py").write_text(textwrap.dedent('''
        class Damped:
            PARAMS = {"kd_nm_s_per_rad": 30.0}
            def __init__(self, params, context):
                self.kd = params["kd_nm_s_per_rad"]
            def reset(self, batch):
                pass
            def __call__(self, q, dq, q_d, dq_d, ddq_d):
                return -200.0 * (q - q_d) - self.kd * (dq - dq_d)
        '''))
    (tmp_path / "gone.toml").write_text(textwrap.dedent(SWEEP).replace(
        'controller = ["ismc", "afismc"]', 'controller = ["ismc", "laws.py:Damped"]'))
    exp = load_experiment(tmp_path / "gone.toml")
    (tmp_path / "laws.py").unlink()
    with pytest.raises(ConfigError, match=r"cannot run on this Ray cluster: node .*laws\.py:Damped.*same path"):
        run_study(exp.study, tmp_path / "runs", runner=RayRunner())
    assert not list((tmp_path / "runs" / "gone" / "table").glob("*.parquet"))


def test_a_node_whose_copy_of_a_file_differs_is_named(cluster, tmp_path):
    """The probe each node runs before any chunk hashes the user's files the plan names: another
    copy of the arm or the law at the same path is refused, naming the node and the file."""
    import ray

    from afismc.studies.ray_engine import _probe

    f = tmp_path / "arm.xml"
    f.write_text("<mujoco/>")
    good = hashlib.sha256(f.read_bytes()).hexdigest()
    assert ray.get(_probe.remote([], {str(f): good})) is None
    why = ray.get(_probe.remote([], {str(f): "0" * 64}))
    assert str(f) in why and "other contents" in why


def _descendants(pid: int) -> set[tuple[int, str]]:
    """(pid, start time) of every process below ``pid`` whose command line names Ray."""
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        try:
            tasks = os.listdir(f"/proc/{p}/task")
        except OSError:
            continue
        for task in tasks:
            try:
                with open(f"/proc/{p}/task/{task}/children") as f:
                    kids = [int(c) for c in f.read().split()]
            except OSError:
                continue
            for k in kids:
                todo.append(k)
                try:
                    with open(f"/proc/{k}/cmdline", "rb") as f:
                        ours = b"ray" in f.read()
                    with open(f"/proc/{k}/stat") as f:
                        start = f.read().rsplit(")", 1)[1].split()[19]
                except OSError:
                    continue                              # gone meanwhile
                if ours:
                    out.add((k, start))
    return out


def _alive(pid: int, start: str) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[19] == start
    except OSError:
        return False


@pytest.mark.slow   # (make test-long; tens of seconds of Ray start-up and kills)
@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="needs Linux's /proc")
def test_a_sigkilled_driver_leaves_no_ray_process_behind(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "raysweep.toml"
    path.write_text(textwrap.dedent(SWEEP.replace("duration_s = 1.0", "duration_s = 4.0").replace("chunk_runs = 6",
                                                                                                   "chunk_runs = 2")))
    p = subprocess.Popen([sys.executable, "-m", "afismc.apps.cli", "run", str(path), "--engine", "ray", "--out",
                          str(tmp_path / "runs")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    table = tmp_path / "runs" / "raysweep" / "table"
    t0 = time.monotonic()
    while not list(table.glob("chunk-*.parquet")):
        assert time.monotonic() - t0 < 240 and p.poll() is None, "no chunk was ever written"
        time.sleep(0.2)
    ray_procs = _descendants(p.pid)
    assert ray_procs                                              # Ray's head and workers run
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    t0 = time.monotonic()
    while any(_alive(*rp) for rp in ray_procs) and time.monotonic() - t0 < 30:
        time.sleep(0.5)
    left = [rp for rp in ray_procs if _alive(*rp)]
    assert left == [], f"{len(left)} of Ray's {len(ray_procs)} processes outlived the killed driver"


@pytest.mark.slow
def test_without_an_address_a_stale_cluster_file_is_not_joined(tmp_path):
    """Ray's ray_current_cluster file naming a cluster that is gone made ray.init(address=None) retry
    for ever; without --address afismc starts a local instance of its own."""
    import os
    import subprocess
    import sys
    import tempfile

    ray_tmp = Path(tempfile.mkdtemp(prefix="r", dir="/tmp"))          # Ray's socket paths must be short
    (ray_tmp / "ray_current_cluster").write_text("127.0.0.1:1\n")        # nothing listens there
    path = tmp_path / "raysweep.toml"
    path.write_text(textwrap.dedent(SWEEP.replace("duration_s = 1.0", "duration_s = 0.1")))
    r = subprocess.run([sys.executable, "-m", "afismc.apps.cli", "run", str(path), "--engine", "ray", "--out",
                        str(tmp_path / "runs")], capture_output=True, text=True, timeout=240,
                       env=dict(os.environ, RAY_TMPDIR=str(ray_tmp)))
    import shutil
    shutil.rmtree(ray_tmp, ignore_errors=True)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    assert (tmp_path / "runs" / "raysweep" / "summary.json").exists()


@pytest.mark.slow   # (make test-long; a Ray start-up of its own)
def test_a_laws_failure_on_a_worker_is_one_line_naming_the_law_and_the_node(tmp_path):
    """A user's law that raises in a Ray worker: exit 2 and one error line naming the chunk, the
    node and the law (was Ray's remote traceback with ANSI colours)."""
    import subprocess
    import sys

    (tmp_path / "laws.py").write_text(textwrap.dedent('''
        class Boom:
            PARAMS = {}
            def __init__(self, params, context):
                pass
            def reset(self, batch):
                self.k = 0
            def __call__(self, q, dq, q_d, dq_d, ddq_d):
                self.k += 1
                if self.k == 5:
                    raise ArithmeticError("no torque today")
                return 0.0 * q
        '''))
    (tmp_path / "mine.toml").write_text(textwrap.dedent(SWEEP).replace(
        'controller = ["ismc", "afismc"]', 'controller = ["laws.py:Boom"]').replace("runs = 12", "runs = 2"))
    r = subprocess.run([sys.executable, "-m", "afismc.apps.cli", "run", "mine.toml", "--engine", "ray", "--out",
                        "runs"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    out = r.stdout + r.stderr
    assert r.returncode == 2, out[-3000:]
    errors = [x for x in out.splitlines() if x.startswith("error:")]
    assert len(errors) == 1 and "\x1b[" not in out and "Traceback" not in out, out[-3000:]
    assert "on node" in errors[0] and "laws.py:Boom" in errors[0] and "no torque today" in errors[0], errors[0]
