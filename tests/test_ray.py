"""The Ray engine: a study on a two-node Ray cluster on this machine, one worker killed mid-study,
gives the local engine's table bit for bit."""

from __future__ import annotations

import os
import signal
import textwrap
import threading
import time

import pytest

from afismc.experiment import load_experiment
from afismc.studies import table as tbl
from afismc.studies.study import run_study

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
