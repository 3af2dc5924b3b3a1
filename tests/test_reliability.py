"""Surviving the hostile world: signals at any moment, a full disk, two runs into one folder, a
flipped bit in a record.  Each ends with a clear message, a distinct exit code and nothing on
disk that claims to be complete but is not."""

from __future__ import annotations

import json
import os
import random
import re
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
    """Run LONG and signal it ``after_s`` after its long case opened its logs (0.3 s: while its
    tick compiles), or, with ``after_s`` None, once that case reports its first ticks done (mid-run,
    whatever the compile took; its record then holds thousands of steps, not the 130,000 a fixed
    3 s gave, which took 16 s to read back)."""
    exp = tmp_path / "long.toml"
    exp.write_text(textwrap.dedent(LONG.format(duration=duration)))
    p = afismc("run", exp, "--out", tmp_path / "runs", "--no-plots",
               env=dict(os.environ, AFISMC_PROGRESS_EVERY_S="0.05"))
    folder = tmp_path / "runs" / "long"
    t0 = time.monotonic()                   # the long case has opened its logs; next: compile, then run
    head = []
    if after_s is None:
        while True:                         # "[2/3] long: 1500/300000 ticks ...": it is stepping
            line = p.stdout.readline()
            head.append(line)
            assert line and time.monotonic() - t0 < 120, "the long case never reported a tick"
            if re.match(r"\[2/3\] long: [1-9]\d*/", line):
                break
    else:
        while not list(folder.glob(".long.mcap.*.partial")):
            assert time.monotonic() - t0 < 120, "the long case never opened its log"
            time.sleep(0.02)
        time.sleep(after_s)
    p.send_signal(sig)
    out, _ = p.communicate(timeout=120)
    return p.returncode, "".join(head) + out, tmp_path / "runs" / "long"


@pytest.mark.parametrize("sig, code, after_s", [
    # (the handler's path is one for both signals: SIGTERM's stays in make test)
    pytest.param(signal.SIGINT, 130, 0.3, id="SIGINT-at-compile", marks=pytest.mark.slow),
    pytest.param(signal.SIGTERM, 143, 0.3, id="SIGTERM-at-compile"),
    pytest.param(signal.SIGINT, 130, None, id="SIGINT-mid-run"),
    pytest.param(signal.SIGTERM, 143, None, id="SIGTERM-mid-run", marks=pytest.mark.slow)])   # one suffices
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
    if after_s is None:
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
    exp.write_text(textwrap.dedent(LONG.format(duration=300.0)))   # the first run holds the folder until killed
    first = afismc("run", exp, "--out", tmp_path / "runs", "--no-plots", "--no-logs")
    wait_for(tmp_path / "runs" / "long" / ".afismc.lock")
    second = afismc("run", exp, "--out", tmp_path / "runs", "--no-plots", "--no-logs")
    out, _ = second.communicate(timeout=120)
    first.send_signal(signal.SIGTERM)
    first.communicate(timeout=120)
    assert second.returncode == 3, out
    assert f"another run (pid {first.pid}) is writing here" in out and "--out" in out


def test_a_dead_runs_lock_is_taken_over(tmp_path):
    (tmp_path / ".afismc.lock").write_text(str(os.getppid()))   # a live pid, but no lock held: not a holder
    with FolderLock(tmp_path) as lock:
        assert lock.held and (tmp_path / ".afismc.lock").read_text() == str(os.getpid())
        with pytest.raises(OutputError, match=f"another run \\(pid {os.getpid()}\\) is writing here"):
            FolderLock(tmp_path).__enter__()
    assert not (tmp_path / ".afismc.lock").exists()


_RACE = """
import os, sys, time
from afismc.files import FolderLock
from afismc.errors import OutputError
start = float(sys.argv[2])
while time.time() < start:
    pass
try:
    with FolderLock(sys.argv[1]):
        with open(os.path.join(sys.argv[1], "holders"), "a") as f:
            f.write(f"+{os.getpid()}\\n")
        time.sleep(0.2)
        with open(os.path.join(sys.argv[1], "holders"), "a") as f:
            f.write(f"-{os.getpid()}\\n")
except OutputError:
    pass
"""


@pytest.mark.slow   # (make test-long: 10 s of racing processes; two runs into one folder stays here)
def test_the_folder_lock_has_one_holder_among_racers(tmp_path):
    """Six processes take the lock at one instant, six times, with a dead run's lock file there on
    every other round: never two holders at once (the old pid-file lock had two in 2-5 of 40)."""
    for trial in range(6):
        folder = tmp_path / f"t{trial}"
        folder.mkdir()
        if trial % 2:
            (folder / ".afismc.lock").write_text("999999999")
        start = time.time() + 1.5
        procs = [subprocess.Popen([sys.executable, "-c", _RACE, str(folder), repr(start)]) for _ in range(6)]
        for p in procs:
            p.wait(timeout=60)
        events = (folder / "holders").read_text().split()
        depth = 0
        for e in events:
            depth += 1 if e.startswith("+") else -1
            assert depth <= 1, events
        assert events.count(events[0]) == 1 and len(events) >= 2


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


def test_a_planted_temporary_link_is_never_written_through(tmp_path, monkeypatch):
    """Temporary names are unique per process and call, and created with O_EXCL | O_NOFOLLOW: a
    link planted under the old fixed name, or under the very name drawn, is not followed."""
    import afismc.files as files

    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "runs" / "ramp"
    out.mkdir(parents=True)
    for name in ("case.mcap", "summary.json", "ramp.npz"):          # the old fixed names
        (out / f".{name}.partial").symlink_to(victim)
    monkeypatch.setattr(files.secrets, "token_hex", lambda n: "beef")
    (tmp_path / f".x.json.{os.getpid()}.beef.partial").symlink_to(victim)
    with pytest.raises(OutputError, match="cannot find a free temporary name"):
        files.write_text(tmp_path / "x.json", "overwrite?")
    monkeypatch.undo()
    files.write_text(tmp_path / "y.json", "fine")
    assert victim.read_text() == "precious" and (tmp_path / "y.json").read_text() == "fine"


def test_atomic_flushes_the_file_before_renaming_it(tmp_path, monkeypatch):
    import afismc.files as files

    calls = []
    real = os.fsync
    monkeypatch.setattr(files.os, "fsync", lambda fd: (calls.append(os.readlink(f"/proc/self/fd/{fd}")), real(fd)))
    files.write_text(tmp_path / "a.txt", "x")
    assert len(calls) == 1 and calls[0].endswith(".partial")


@pytest.mark.parametrize("stem", ["..", ".hidden", "a b"])
def test_an_experiment_name_that_is_not_a_plain_file_name_is_refused(tmp_path, stem):
    from afismc.errors import ConfigError
    from afismc.experiment import load_experiment

    path = tmp_path / f"{stem}.toml"
    path.write_text('[[cases]]\nname = "a"\ncontroller = "ctc"\n')
    with pytest.raises(ConfigError, match="names the output folder runs/<name>; allowed: letters"):
        load_experiment(path)


@pytest.mark.parametrize("element", ['<include file="/etc/passwd"/>',
                                     '<asset><mesh name="m" file="/etc/hostname"/></asset>',
                                     '<compiler meshdir="/etc"/>'])
def test_a_records_mjcf_that_names_files_is_not_compiled(record, tmp_path, element):
    from afismc.logs.rerun_log import self_contained

    xml = read_mcap(record).attachments["plant.xml"].decode()
    crafted = xml.replace("<worldbody>", element + "<worldbody>", 1)
    assert self_contained(xml, "r") == xml
    with pytest.raises(RecordError, match=r"names a file \(<(include|mesh file|compiler meshdir)"):
        self_contained(crafted, "r.mcap")


TUNE = """
description = "a tuning to interrupt"
[defaults]
duration_s = 1.0
[[cases]]
name = "pid"
controller = "pid"
[tuning]
cases = ["pid"]
budget = {budget}
duration_s = {duration}
reference = {{kind = "step", height_rad = [0.1]}}
"""


def _journal_states(path: Path) -> dict:
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    try:
        study = optuna.load_study(study_name="pid", storage=JournalStorage(JournalFileBackend(str(path))))
    except KeyError:              # the journal exists, its study's record not yet: no trial either
        return {}
    states: dict = {}
    for t in study.get_trials(deepcopy=False):
        states[t.state.name] = states.get(t.state.name, 0) + 1
    return states


@pytest.mark.parametrize("sig, code", [pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow),  # (one suffices)
                                       (signal.SIGTERM, 143)])
def test_an_interrupted_tuning_exits_with_the_signal_and_writes_nothing_tuned(tmp_path, sig, code):
    """The interrupt raised in Optuna's worker thread reaches the main thread: the exit says so, no
    tuning.json presents the start as tuned, the cut trial is failed (not RUNNING) and a resumed
    tuning finishes its budget with the start's value finite."""
    exp = tmp_path / "tune.toml"
    exp.write_text(TUNE.format(budget=400, duration=3.0))       # far more trials than run before the signal
    p = afismc("tune", exp, "--out", tmp_path / "runs")
    journal = tmp_path / "runs" / "tune" / "tuning" / "pid.journal"
    wait_for(journal)
    t0 = time.monotonic()                                      # the signal comes once a trial has finished
    while not _journal_states(journal).get("COMPLETE"):
        assert time.monotonic() - t0 < 120 and p.poll() is None, "no trial finished"
        time.sleep(0.05)
    p.send_signal(sig)
    out, _ = p.communicate(timeout=180)
    assert p.returncode == code, out
    assert "Traceback" not in out and not (tmp_path / "runs" / "tune" / "tuning.json").exists()
    states = _journal_states(journal)
    assert "RUNNING" not in states
    budget = sum(states.values()) + 2                          # the resumed tuning runs two trials more
    again = afismc("tune", exp, "--out", tmp_path / "runs", "--budget", budget)
    out, _ = again.communicate(timeout=600)
    assert again.returncode == 0, out
    result = json.loads((tmp_path / "runs" / "tune" / "tuning.json").read_text())["results"][0]
    assert len(result["trace"]) == budget and result["start_value"] is not None and result["trace"][0] is not None


def test_a_torn_journal_is_repaired_and_a_garbage_one_refused(tmp_path):
    exp = tmp_path / "tune.toml"
    exp.write_text(TUNE.format(budget=3, duration=0.2))
    first = afismc("tune", exp, "--out", tmp_path / "runs")
    out, _ = first.communicate(timeout=300)
    assert first.returncode == 0, out
    journal = tmp_path / "runs" / "tune" / "tuning" / "pid.journal"
    whole = journal.read_bytes()
    journal.write_bytes(whole + b'{"op_code": 4, "worker_id": "x", "tri')           # what a kill leaves
    (tmp_path / "tune.toml").write_text(TUNE.format(budget=4, duration=0.2))
    grown = afismc("tune", exp, "--out", tmp_path / "runs")
    out, _ = grown.communicate(timeout=300)
    assert grown.returncode == 0 and "its last record was cut off" in out, out
    journal.write_bytes(b"garbage\n" + whole)
    bad = afismc("tune", exp, "--out", tmp_path / "runs")
    out, _ = bad.communicate(timeout=300)
    assert bad.returncode == 2 and f"{journal}: the tuning journal is damaged at line 1" in out, out


def test_an_exception_in_a_trial_is_not_swallowed(monkeypatch):
    from afismc.sim.case import case_from_dict
    from afismc.sim.references import StepRef
    from afismc.studies import tuning

    def broken(*a, **k):
        raise ZeroDivisionError("in the objective")

    monkeypatch.setattr(tuning, "score", broken)
    case = case_from_dict({}, {"name": "pid", "controller": "pid", "duration_s": 0.1})
    with pytest.raises(ZeroDivisionError, match="in the objective"):
        tuning.tune_case(case, tuning.TuningConfig(cases=("pid",), budget=3, reference=StepRef(), duration_s=0.1))


def test_a_cut_or_flipped_rrd_is_refused(record, tmp_path):
    from afismc.logs.rerun_log import check_rrd, rrd_from_mcap

    rrd, _ = rrd_from_mcap(record, tmp_path / "r.rrd")
    check_rrd(rrd)
    data = rrd.read_bytes()
    (tmp_path / "cut.rrd").write_bytes(data[: len(data) // 2])
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 4
    (tmp_path / "flip.rrd").write_bytes(bytes(flipped))
    for bad in ("cut.rrd", "flip.rrd"):
        with pytest.raises(RecordError, match="a damaged Rerun recording"):
            check_rrd(tmp_path / bad)


def test_a_case_named_twice_in_view_is_refused(record):
    from afismc.apps.viewer import prepare
    from afismc.errors import ConfigError

    with pytest.raises(ConfigError, match="--cases: '0' is named twice"):
        prepare(record.parent, ["0", "0"], record.parent / "v")


@pytest.mark.parametrize("what", ["journal", "chunk"])
def test_a_full_disk_under_a_tuning_journal_or_a_study_chunk_is_exit_3(tmp_path, what):
    """A write past the file-size limit (EFBIG, as a full disk's ENOSPC) while Optuna appends to the
    journal, or while a study writes a chunk: exit 3 naming where, no traceback."""
    if what == "journal":
        exp = tmp_path / "tune.toml"
        exp.write_text(TUNE.format(budget=40, duration=0.05))
        p = afismc("tune", exp, "--out", tmp_path / "runs", preexec=_limit_file_size(6_000))
    else:
        exp = tmp_path / "mc.toml"
        exp.write_text('[defaults]\nduration_s = 0.05\n[defaults.uncertainty]\nparam_spread = 0.1\n'
                       '[[cases]]\nname = "c"\ncontroller = "pid"\n[montecarlo]\nruns = 4000\nchunk_runs = 2000\n')
        p = afismc("run", exp, "--out", tmp_path / "runs", "--no-plots", preexec=_limit_file_size(20_000))
    out, _ = p.communicate(timeout=300)
    assert p.returncode == 3 and "Traceback" not in out, out
    assert ("cannot write its journal" if what == "journal" else "cannot write") in out, out


def test_a_record_whose_mjcf_does_not_compile_is_a_record_error(record, tmp_path):
    import dataclasses

    from afismc.logs.rerun_log import record_from_mcap, write_rrd

    rec = record_from_mcap(read_mcap(record), str(record))
    broken = dataclasses.replace(rec, mjcf_xml=rec.mjcf_xml.replace("<worldbody>", "<worldbody><bogus/>", 1))
    with pytest.raises(RecordError, match="its plant.xml does not compile"):
        write_rrd(broken, tmp_path / "x.rrd")


def test_numba_caches_each_kernel_module_by_the_sources_it_calls(tmp_path):
    """A cached law compiled against an older fuzzy kernel is never reused: each kernel module's
    cache folder is named by a hash of its source and of the afismc modules it imports, so an
    edit of fuzzy.py moves pid.py's and ismc.py's folders; an edit of plots.py (no kernel imports
    it) moves none."""
    import os
    import shutil
    import subprocess
    import sys

    import afismc

    pkg = tmp_path / "tree" / "afismc"
    shutil.copytree(os.path.dirname(afismc.__file__), pkg, ignore=shutil.ignore_patterns("__pycache__"))
    kernels = ["controllers/pid.py", "controllers/ismc.py", "controllers/ctc.py", "sim/metrics.py",
               "robots/planar3.py"]
    probe = ("import sys; from pathlib import Path; from afismc.jit import module_digest, cache_root; "
             "print(cache_root()); [print(module_digest(Path(sys.argv[1]) / k)) for k in sys.argv[2:]]")

    def digests():
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AFISMC_CACHE_DIR")} \
            | {"PYTHONPATH": str(pkg.parent)}                 # the package's own cache folder, whatever the caller set
        out = subprocess.run([sys.executable, "-c", probe, str(pkg), *kernels], env=env, cwd=tmp_path,
                             capture_output=True, text=True, check=True).stdout.split()
        assert out[0] == str(pkg / "__pycache__" / "numba")
        return dict(zip(kernels, out[1:]))

    first = digests()
    assert digests() == first                            # same sources, same folders
    plots = pkg / "plots.py"
    plots.write_text(plots.read_text().replace('"""PNG plots', '"""PNG plots (an edited docstring)', 1))
    assert digests() == first
    fuzzy = pkg / "controllers" / "fuzzy.py"
    fuzzy.write_text(fuzzy.read_text() + "\n# an edit\n")
    second = digests()
    moved = {k for k in kernels if second[k] != first[k]}
    assert moved == {"controllers/pid.py", "controllers/ismc.py"}


def test_a_fresh_process_loads_the_tick_from_the_cache(tmp_path):
    """The tick with its law and belief compiled in is a generated module whose run_ticks numba
    caches: a second process compiles nothing (numba's own cache statistics say so)."""
    import subprocess
    import sys

    probe = ("from afismc.sim.case import case_from_dict; from afismc.sim.simulate import run_case; "
             "from afismc.sim import kernel; "
             "r = run_case(case_from_dict({}, {'name': 'x', 'controller': 'ismc', 'duration_s': 0.01})); "
             "(tick,) = kernel._ticks_made.values(); s = tick.tick.stats; "
             "print(len(s.cache_hits), len(s.cache_misses))")
    runs = [subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True,
                           check=True).stdout.split() for _ in range(2)]
    assert runs[1] == ["1", "0"], runs


@pytest.mark.slow
def test_processes_starting_together_on_a_cold_cache_compile_the_tick_once(tmp_path):
    """Two processes that need the same tick at once, with an empty cache: the one that takes the
    tick's lock first compiles it, the other waits and loads it from the cache (numba's own
    statistics: one miss, one hit), rather than both compiling it."""
    import subprocess
    import sys

    probe = ("from afismc.sim.case import case_from_dict; from afismc.sim.simulate import run_case; "
             "from afismc.sim import kernel; "
             "r = run_case(case_from_dict({}, {'name': 'x', 'controller': 'ctc', 'duration_s': 0.01})); "
             "(tick,) = kernel._ticks_made.values(); s = tick.tick.stats; "
             "print(len(s.cache_hits), len(s.cache_misses))")
    env = dict(os.environ, AFISMC_CACHE_DIR=str(tmp_path / "cache"))
    procs = [subprocess.Popen([sys.executable, "-c", probe], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                              text=True) for _ in range(2)]
    outs = sorted(p.communicate(timeout=600)[0].split() for p in procs)
    assert all(p.returncode == 0 for p in procs)
    assert outs == [["0", "1"], ["1", "0"]], outs


def test_a_law_loaded_from_a_file_runs_the_uncached_tick():
    from afismc.sim import kernel

    @kernel.numba.njit
    def closure_law(*args):
        pass

    assert kernel._importable(closure_law) is None
    from afismc.controllers.ismc import ismc_law
    assert kernel._importable(ismc_law) == ("afismc.controllers.ismc", "ismc_law")


def test_ctrl_c_stops_a_slow_law_within_a_second(tmp_path):
    """Issue 30, item 6: a numpy law that takes 40 ms a tick (a 500-tick block is 20 s) stops within
    one tick of SIGINT, not a block: exit 130 well under a second after the signal."""
    (tmp_path / "slow.py").write_text(textwrap.dedent('''
        import time
        import numpy as np
        class Slow:
            PARAMS = {"kp_nm_per_rad": 100.0}
            def __init__(self, params, context):
                self.kp = params["kp_nm_per_rad"]
            def reset(self, batch):
                self.signals = {}
            def __call__(self, q, dq, q_d, dq_d, ddq_d):
                time.sleep(0.04)
                return -self.kp * (q - q_d) - 10.0 * (dq - dq_d)
        '''))
    (tmp_path / "slow.toml").write_text('[defaults]\nduration_s = 5.0\n[[cases]]\nname = "slow"\n'
                                        'controller = "slow.py:Slow"\n')
    p = afismc("run", "slow.toml", "--out", "runs", cwd=tmp_path)
    wait_for(tmp_path / "runs" / "slow" / ".afismc.lock")
    time.sleep(3.0)
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 130, out
    assert time.monotonic() - t0 < 1.0, out


def test_ctrl_c_during_a_long_3d_paths_inverse_kinematics_exits_at_once(tmp_path):
    """The inverse kinematics of a 3D path runs at load, point after point: a 600 s path at 1 kHz
    takes over a minute there, and a Ctrl-C used to wait for all of it; it is checked every 256
    points now.  Measured: exit 130 about 1.5 s after the signal (without the check: over 2 min);
    asserted: within 15 s."""
    exp = tmp_path / "long.toml"
    exp.write_text('[defaults]\nduration_s = 600.0\n[defaults.reference]\nkind = "circle"\n'
                   'center_m = [0.3, 0.0, 0.2]\nnormal = [0.0, 1.0, 0.0]\nradius_m = 0.05\nperiod_s = 4.0\n'
                   'q0_rad = [0.3, 0.5, -0.6]\n[[cases]]\nname = "c"\ncontroller = "ctc"\n')
    p = afismc("run", exp, "--out", tmp_path / "runs", "--no-logs", "--no-plots")
    time.sleep(8.0)                                   # well into the load (imports take ~1.5 s)
    assert p.poll() is None
    p.send_signal(signal.SIGINT)
    t0 = time.monotonic()
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 130 and time.monotonic() - t0 < 15, (p.returncode, time.monotonic() - t0, out[-2000:])
    assert "Traceback" not in out
    # and it said how far it got (every 5 s; it was silent for minutes)
    assert re.search(r"reference: inverse kinematics of arm \w+: \d+ of 600000 path points \(\d+ %\)", out), out[-2000:]
