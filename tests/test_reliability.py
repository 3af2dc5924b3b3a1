"""Surviving the hostile world: signals at any moment, a full disk, two runs into one folder, a
flipped bit in a record.  Each ends with a clear message, a distinct exit code and nothing on
disk that claims to be complete but is not."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from afismc.errors import OutputError, RecordError
from afismc.files import FolderLock
from afismc.logs.mcap_log import read_mcap, verify

ROOT = Path(__file__).resolve().parent.parent
LONG = """
description = "a long run"
[defaults]
duration_s = {duration}
[defaults.reference]
kind = "sine"
[[cases]]
name = "first"
controller = "ctc"
duration_s = 0.2
[[cases]]
name = "long"
controller = "afismc"
[[cases]]
name = "never"
controller = "smc"
"""


def afismc(*args, cwd=ROOT, preexec=None, **kw):
    """The command line in a fresh process (what a user runs)."""
    return subprocess.Popen([sys.executable, "-m", "afismc.apps.cli", *map(str, args)], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, preexec_fn=preexec, **kw)


def wait_for(path: Path, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not path.exists():
        assert time.monotonic() - t0 < timeout, f"{path} never appeared"
        time.sleep(0.02)


def _interrupt(tmp_path, sig, after_s: float, duration: float):
    exp = tmp_path / "long.toml"
    exp.write_text(textwrap.dedent(LONG.format(duration=duration)))
    p = afismc("run", exp, "--out", tmp_path / "runs", "--no-plots")
    partial = tmp_path / "runs" / "long" / ".long.mcap.partial"
    wait_for(partial)                       # the long case has opened its logs; next: compile, then run
    time.sleep(after_s)
    p.send_signal(sig)
    out, _ = p.communicate(timeout=120)
    return p.returncode, out, tmp_path / "runs" / "long"


@pytest.mark.parametrize("sig, code, after_s", [(signal.SIGINT, 130, 0.3), (signal.SIGTERM, 143, 0.3),
                                                (signal.SIGINT, 130, 3.0), (signal.SIGTERM, 143, 3.0)],
                         ids=["SIGINT-at-compile", "SIGTERM-at-compile", "SIGINT-mid-run", "SIGTERM-mid-run"])
def test_a_signal_at_any_moment_ends_cleanly(tmp_path, sig, code, after_s):
    rc, out, folder = _interrupt(tmp_path, sig, after_s, duration=300.0)
    name = signal.Signals(sig).name
    assert rc == code, out
    assert f"interrupted by {name}" in out and "Traceback" not in out
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["interrupted"]["cases_not_run"] == ["never"]
    assert [c["status"] for c in summary["cases"]] == ["ok", "interrupted"]
    cut = summary["cases"][1]
    assert cut["error"] == f"interrupted by {name}" and cut["steps_completed"] < 300_000
    run = read_mcap(folder / "long.mcap")               # finished (indexed read) and marked failed
    assert run.status == "failed" and run.statuses[-1]["error"] == f"interrupted by {name}"
    assert int(run.statuses[-1]["steps_completed"]) == cut["steps_completed"] == len(run.t_s)
    assert read_mcap(folder / "first.mcap").status == "ok"
    assert not list(folder.glob(".*.partial")) and not (folder / ".afismc.lock").exists()
    if after_s > 1:
        assert cut["steps_completed"] > 0


def test_ctrl_c_on_a_study_keeps_its_chunks_and_resumes(tmp_path):
    exp = tmp_path / "mc.toml"
    exp.write_text((ROOT / "experiments" / "montecarlo.toml").read_text().replace("runs = 1000", "runs = 400")
                   .replace("[montecarlo]", "[montecarlo]\nchunk_runs = 50").replace("duration_s = 10.0",
                                                                                      "duration_s = 1.0"))
    p = afismc("run", exp, "--out", tmp_path / "runs")
    wait_for(tmp_path / "runs" / "mc" / "table" / "chunk-000001.parquet")
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 130, out                           # not a segfault (-11), not 0
    assert "resume" in out and "Traceback" not in out
    folder = tmp_path / "runs" / "mc"
    assert not (folder / "summary.json").exists()             # nothing claims the study is complete
    done = len(list((folder / "table").glob("chunk-*.parquet")))
    assert 2 <= done < 8
    p = afismc("run", exp, "--out", tmp_path / "runs")
    out, _ = p.communicate(timeout=300)
    assert p.returncode == 0, out
    s = json.loads((folder / "summary.json").read_text())["study"]
    assert s["chunks_resumed"] == done and s["runs"] == 400


def _limit_file_size(limit: int):
    def preexec():
        import resource
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)          # a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


@pytest.mark.parametrize("limit", [200_000, 3_000_000], ids=["mcap-hits-it", "rrd-hits-it"])
def test_a_full_disk_ends_the_run_with_a_clear_error_and_no_hang(tmp_path, limit):
    exp = tmp_path / "disk.toml"
    exp.write_text(textwrap.dedent(LONG.format(duration=4.0)).replace('duration_s = 0.2\n', 'duration_s = 4.0\n'))
    p = afismc("run", exp, "--out", tmp_path / "runs", "--no-plots", preexec=_limit_file_size(limit))
    out, _ = p.communicate(timeout=240)                      # the test fails (no hang) if this times out
    assert p.returncode == 3, out
    assert "cannot" in out and "Traceback" not in out and str(tmp_path / "runs" / "disk") in out
    folder = tmp_path / "runs" / "disk"
    assert not (folder / "summary.json").exists()
    for f in folder.glob("*.mcap"):                          # whatever has a final name is whole
        assert verify(f) == "complete"


def test_two_runs_into_one_folder_the_second_refuses(tmp_path):
    exp = tmp_path / "long.toml"
    exp.write_text(textwrap.dedent(LONG.format(duration=30.0)))
    first = afismc("run", exp, "--out", tmp_path / "runs", "--no-plots", "--no-logs")
    wait_for(tmp_path / "runs" / "long" / ".afismc.lock")
    second = afismc("run", exp, "--out", tmp_path / "runs", "--no-plots", "--no-logs")
    out, _ = second.communicate(timeout=120)
    first.send_signal(signal.SIGTERM)
    first.communicate(timeout=120)
    assert second.returncode == 3, out
    assert f"another run (pid {first.pid}) is writing here" in out and "--out" in out


def test_a_dead_runs_lock_is_taken_over(tmp_path):
    (tmp_path / ".afismc.lock").write_text("999999999")     # no such process
    with FolderLock(tmp_path) as lock:
        assert lock.held and (tmp_path / ".afismc.lock").read_text() == str(os.getpid())
    assert not (tmp_path / ".afismc.lock").exists()


def test_an_unwritable_output_folder_is_refused_before_the_work(tmp_path):
    if os.geteuid() == 0:
        blocked = tmp_path / "file"          # root writes anywhere: a file where the folder should be
        blocked.write_text("x")
        out_root = blocked
    else:
        out_root = tmp_path / "ro"
        out_root.mkdir()
        out_root.chmod(0o500)
    t0 = time.monotonic()
    p = afismc("run", ROOT / "experiments" / "ramp.toml", "--out", out_root)
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 3 and "cannot write there" in out, out
    assert time.monotonic() - t0 < 60


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    from afismc.logs.mcap_log import McapSink
    from afismc.sim.case import case_from_dict
    from afismc.sim.simulate import run_case

    out = tmp_path_factory.mktemp("record")
    run_case(case_from_dict({}, {"name": "r", "controller": "ismc", "duration_s": 1.5}),
             sinks=(McapSink(out / "r.mcap"),))
    return out / "r.mcap"


def test_every_single_bit_flip_in_a_record_is_noticed(record, tmp_path):
    data = record.read_bytes()
    rng = random.Random(1)
    noticed = 0
    for trial in range(60):
        bad = bytearray(data)
        i = rng.randrange(len(bad))
        bad[i] ^= 1 << rng.randrange(8)
        p = tmp_path / f"flip{trial}.mcap"
        p.write_bytes(bytes(bad))
        try:
            state = verify(p)
            run = read_mcap(p, streaming=state == "cut off")
        except RecordError:
            noticed += 1
            continue
        assert state == "cut off" or not run.complete, f"flip at byte {i} went unnoticed"
        noticed += 1
    assert noticed == 60


@pytest.mark.parametrize("content, message", [(b"", "empty file"), (b"garbage" * 10, "not an MCAP file")])
def test_empty_and_garbage_records_are_refused(tmp_path, content, message):
    p = tmp_path / "x.mcap"
    p.write_bytes(content)
    with pytest.raises(RecordError, match=message):
        read_mcap(p)
    r = afismc("rrd", p)
    out, _ = r.communicate(timeout=60)
    assert r.returncode == 2 and message in out
    v = afismc("view", "--print-only", p)
    out, _ = v.communicate(timeout=60)
    assert v.returncode == 2 and message in out


def test_a_cut_off_record_says_how_many_steps_it_kept(record, tmp_path):
    data = record.read_bytes()
    p = tmp_path / "cut.mcap"
    p.write_bytes(data[: len(data) * 2 // 3])
    assert verify(p) == "cut off"
    with pytest.raises(RecordError, match="cut off"):
        read_mcap(p)
    r = afismc("rrd", p, "-o", tmp_path / "cut.rrd")
    out, _ = r.communicate(timeout=120)
    assert r.returncode == 0 and "of 1500 steps: the file was cut off" in out, out


def test_the_output_error_names_the_file(tmp_path):
    from afismc.files import atomic

    target = tmp_path / "missing" / "x.json"
    with pytest.raises(OutputError, match=str(target)):
        with atomic(target) as tmp:
            tmp.write_text("{}")
