"""Peak memory as a study reports it, and the bench's study summary measured alone."""

import json
import subprocess
import sys

import numpy as np
import pytest

_CHILD = "from afismc.studies.study import peak_rss_mb; print(peak_rss_mb())"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmHWM is Linux's")
def test_a_study_started_by_a_large_process_reports_its_own_peak_not_its_parents():
    """getrusage's ru_maxrss carries the forking process's peak across exec (a study the bench
    started reported the bench's own 600 MB); peak_rss_mb reads the program's own high-water mark."""
    code = "import resource; print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)"
    held = np.ones(60_000_000)                          # 480 MB resident in this process
    held[::512] = 2.0
    inherited = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout)
    own = float(subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, check=True).stdout)
    assert inherited > 400.0                            # the kernel's behaviour this guards against
    assert own < 300.0, own
    del held


def test_the_bench_measures_the_summary_alone_on_tables_it_writes():
    from afismc.apps.bench import bench_summary

    out = bench_summary((300, 3000), log=lambda *_: None)
    assert sorted(out) == ["300", "3000"]
    for n, r in out.items():
        assert r["runs"] == int(n) and np.isfinite(r["p50_rms_rad"]) and r["summary_seconds"] > 0
        assert r["peak_rss_mb"] >= r["peak_after_read_mb"] >= r["peak_before_mb"] > 50
        assert r["added_mb"] == pytest.approx(r["peak_rss_mb"] - r["peak_after_read_mb"])
    json.dumps(out)
