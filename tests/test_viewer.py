"""afismc view: which recording a run folder, a study, an .rrd or an .mcap becomes; several cases in
one recording; the CLI's refusals.  (The web viewer in a real browser: tests/test_web.py.)"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from rrd_read import rrd_rows, rrd_values

from afismc.apps import viewer
from afismc.apps.cli import main
from afismc.errors import ConfigError, RecordError
from afismc.sim.simulate import run_batch, run_case
from afismc.studies.sweep import StudyPlan

# its module fixtures are built once, on one xdist worker (make test: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("viewer")

ROOT = Path(__file__).resolve().parents[1]


def _short(src: Path, dst: Path, **subs) -> Path:
    text = src.read_text()
    for old, new in subs.items():
        assert old in text, old
        text = text.replace(old, new)
    dst.write_text(text)
    return dst


@pytest.fixture(scope="module")
def ramp(tmp_path_factory):
    """A fresh ramp run (three cases, 2 s each), logs and all."""
    tmp = tmp_path_factory.mktemp("view")
    exp = _short(ROOT / "experiments/ramp.toml", tmp / "ramp.toml", **{"duration_s = 10.0": "duration_s = 2.0"})
    r = CliRunner().invoke(main, ["run", str(exp), "--out", str(tmp / "runs"), "--no-plots"])
    assert r.exit_code == 0, r.output
    return tmp / "runs" / "ramp"


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("study")
    exp = _short(ROOT / "experiments/montecarlo.toml", tmp / "mc.toml",
                 **{"runs = 1000": "runs = 5", "duration_s = 10.0": "duration_s = 1.0"})
    r = CliRunner().invoke(main, ["run", str(exp), "--out", str(tmp / "runs")])
    assert r.exit_code == 0, r.output
    return tmp / "runs" / "mc"


def test_ramp_has_three_cases(ramp):
    assert [c["name"] for c in json.loads((ramp / "summary.json").read_text())["cases"]] == ["AFISMC", "ISMC", "CTC"]


def test_several_cases_become_one_recording_each_under_its_path(ramp, tmp_path):
    rrd, what = viewer.prepare(ramp, None, tmp_path)
    assert rrd.parent == tmp_path and "3 cases side by side" in what
    rows = rrd_rows(rrd)
    n = rows["/cases/AFISMC/world/link1"]
    assert n == 2000                                           # a pose per step of a 2 s case at 1 kHz
    for case in ("AFISMC", "ISMC", "CTC"):
        assert rows[f"/cases/{case}/world/tip/actual"] == n
        assert f"/cases/{case}/world/tip/reference" in rows
        for j in ("j1", "j2", "j3"):
            assert rows[f"/cases/{case}/plots/e/{j}"] == n
            assert rows[f"/cases/{case}/plots/tau/{j}/tau"] == n
    assert not any(p.startswith(("/world", "/plots")) for p in rows)     # nothing outside /cases
    # each case's own series, exactly as its MCAP holds them
    from afismc.logs.mcap_log import read_mcap
    for case in ("ISMC", "CTC"):
        sig = read_mcap(ramp / f"{case}.mcap").signals
        np.testing.assert_array_equal(rrd_values(rrd, f"/cases/{case}/plots/tau/j2/tau"), sig["tau_cmd_nm"][:, 1])


def test_cases_picks_some_and_one_case_is_its_own_rrd(ramp, tmp_path):
    rrd, what = viewer.prepare(ramp, ["CTC", "AFISMC"], tmp_path)
    rows = rrd_rows(rrd)
    assert {p.split("/")[2] for p in rows if p.startswith("/cases/")} == {"CTC", "AFISMC"}
    one, _ = viewer.prepare(ramp, ["ISMC"], tmp_path)
    assert one == ramp / "ISMC.rrd"
    with pytest.raises(ConfigError, match=r"--cases: .* no case 'PID'; allowed: 'AFISMC', 'ISMC', 'CTC'"):
        viewer.prepare(ramp, ["PID"], tmp_path)


def test_an_mcap_is_rebuilt_and_a_bad_rrd_refused(ramp, tmp_path):
    rrd, what = viewer.prepare(ramp / "CTC.mcap", None, tmp_path)
    assert rrd.parent == tmp_path and "rebuilt from the record" in what
    assert rrd_rows(rrd)["/world/link2"] == 2000
    bad = tmp_path / "x.rrd"
    bad.write_bytes(b"not a recording")
    with pytest.raises(RecordError, match="not a Rerun recording"):
        viewer.prepare(bad, None, tmp_path)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="not a run folder"):
        viewer.prepare(tmp_path / "empty", None, tmp_path)


def test_a_study_plan_is_rebuilt_from_its_manifest(study):
    manifest = json.loads((study / "study.json").read_text())
    plan = StudyPlan.from_data(manifest["plan"], manifest["experiment"])
    assert plan.fingerprint() == manifest["fingerprint"] and plan.n_runs == 5
    tampered = json.loads(json.dumps(manifest["plan"]))
    tampered["cells"][0]["duration_s"] = "long"
    with pytest.raises(ConfigError, match="plan.cells"):
        StudyPlan.from_data(tampered, "mc")
    del tampered["seed"]
    with pytest.raises(ConfigError, match="not a study plan"):
        StudyPlan.from_data(tampered, "mc")


def test_a_studys_runs_are_shown_as_the_table_has_them(study, tmp_path):
    rrd, what = viewer.prepare(study, ["1", "4"], tmp_path)
    assert "simulated again" in what
    table = pq.read_table(study / "table").to_pydict()
    row = {r: i for i, r in enumerate(table["run"])}
    manifest = json.loads((study / "study.json").read_text())
    plan = StudyPlan.from_data(manifest["plan"], manifest["experiment"])
    rows = rrd_rows(rrd)
    def root_of(i, case):        # the viewer names run i "run i: <cell>#k"; entity paths keep [A-Za-z0-9_-]
        return "/cases/" + "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in f"run {i}: {case.name}")
    for i in (1, 4):
        case = plan.case(i)
        assert f"{root_of(i, case)}/world/link1" in rows
        batch = run_batch([case], record=True)    # plan.case(i) is the table's run i, bit for bit
        for m in ("rms_rad", "cartesian_rms_m", "chattering_nm_per_s"):
            assert batch.metrics[m][0] == table[m][row[i]], m
        res = run_case(case)                      # and the run the viewer records is that run
        root = root_of(i, case)
        for j in range(3):
            np.testing.assert_array_equal(batch.signals["tau_cmd_nm"][0, :, j], res.signals["tau_cmd_nm"][:, j])
            np.testing.assert_array_equal(rrd_values(rrd, f"{root}/plots/tau/j{j + 1}/tau"),
                                          res.signals["tau_cmd_nm"][:, j])
    default, _ = viewer.prepare(study, None, tmp_path)
    assert len({p.split("/")[2] for p in rrd_rows(default) if p.startswith("/cases/")}) == 4
    with pytest.raises(ConfigError, match=r"runs 0\.\.4; got 5"):
        viewer.prepare(study, ["5"], tmp_path)
    with pytest.raises(ConfigError, match="a study's runs are numbers"):
        viewer.prepare(study, ["AFISMC"], tmp_path)


def test_cli_view_print_only_and_refusals(ramp, tmp_path, monkeypatch):
    """--print-only keeps the recording it built for the printed command, and nothing else: a
    refusal, or an .rrd shown as it is, leaves no temporary folder behind."""
    import tempfile

    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    r = CliRunner().invoke(main, ["view", "--print-only", str(ramp)])
    assert r.exit_code == 0, r.output
    cmd = r.output.strip().splitlines()[-1]
    assert "rerun" in cmd and cmd.endswith("cases.rrd") and Path(cmd.split()[-1]).stat().st_size > 100_000
    assert [p.parent for p in temp.glob("afismc-view-*/cases.rrd")] == list(temp.iterdir())
    r = CliRunner().invoke(main, ["view", "--print-only", "--cases", "AFISMC,nope", str(ramp)])
    assert r.exit_code == 2 and "no case 'nope'" in r.output
    r = CliRunner().invoke(main, ["view", "--print-only", str(ramp / "AFISMC.rrd")])
    assert r.exit_code == 0 and r.output.strip().endswith("AFISMC.rrd"), r.output
    assert len(list(temp.iterdir())) == 1                  # the first command's folder alone
    r = CliRunner().invoke(main, ["view", "--web", "--port", "0", str(ramp)])
    assert r.exit_code == 2 and "--port" in r.output


def test_web_viewer_serves_on_localhost_and_stops(ramp, tmp_path):
    import urllib.request

    server = viewer.serve_web(ramp / "AFISMC.rrd", 0, log=tmp_path / "viewer.log")
    try:
        assert server.url.startswith(f"http://127.0.0.1:{server.web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A")
        with urllib.request.urlopen(f"http://127.0.0.1:{server.web_port}/", timeout=10) as page:
            assert page.status == 200 and b"rerun" in page.read().lower()
        assert f"-L {server.grpc_port}:127.0.0.1:{server.grpc_port}" in viewer.tunnel_hint(server)
    finally:
        server.stop()
    assert server.process.poll() is not None
    with pytest.raises(OSError):
        urllib.request.urlopen(f"http://127.0.0.1:{server.web_port}/", timeout=2)


@pytest.mark.parametrize("signame, code", [("SIGINT", 0), ("SIGTERM", 143)])
def test_view_without_a_display_serves_the_web_viewer_and_stops_on_a_signal(ramp, signame, code):
    """No DISPLAY: `afismc view` says so, serves on 127.0.0.1 and prints the URL; Ctrl-C (the way a
    user stops it) ends it with 0, SIGTERM with 143 as the exit table says."""
    import os
    import re
    import signal
    import subprocess
    import sys
    import urllib.request

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    afismc = str(Path(sys.executable).with_name("afismc"))
    proc = subprocess.Popen([afismc, "view", str(ramp / "AFISMC.rrd")], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)
    said = []
    try:
        for line in proc.stdout:
            said.append(line)
            if "Ctrl-C stops the viewer" in line:
                break
        text = "".join(said)
        assert "no display here" in text, text
        url = re.search(r"^open (http://127\.0\.0\.1:(\d+)/\S+)$", text, re.M)
        with urllib.request.urlopen(f"http://127.0.0.1:{url.group(2)}/", timeout=10) as page:
            assert page.status == 200
    finally:
        proc.send_signal(getattr(signal, signame))
        rest = proc.communicate(timeout=30)[0]
    assert proc.returncode == code and "viewer stopped" in rest, text + rest


def test_a_killed_afismc_leaves_no_web_viewer_listening(ramp):
    """SIGKILL of `afismc view`: the viewer it started dies with it (Linux: PR_SET_PDEATHSIG)."""
    import os
    import re
    import signal
    import subprocess
    import sys
    import time
    import urllib.request

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.Popen([str(Path(sys.executable).with_name("afismc")), "view", str(ramp / "AFISMC.rrd")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    said = []
    for line in proc.stdout:
        said.append(line)
        if "Ctrl-C stops the viewer" in line:
            break
    port = re.search(r"^open http://127\.0\.0\.1:(\d+)/", "".join(said), re.M).group(1)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 20:
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=1).close()
        except OSError:
            return                                                   # nothing listens any more
        time.sleep(0.3)
    raise AssertionError(f"the web viewer on port {port} outlived the killed afismc")
