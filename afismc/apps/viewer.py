"""Looking at runs: one recording or several side by side, in Rerun's viewer or served to a browser.

What ``afismc view RUN`` shows:

* an ``.rrd`` file: itself; an ``.mcap``: its recording rebuilt from the record alone;
* a run folder (``runs/<experiment>``) with one case: that case's ``.rrd``; with several: one
  recording of them all (``--cases A,B`` picks some), each under ``/cases/<case>``, the arms side
  by side and their errors, torques and angles overlaid on shared plots (built from their MCAPs);
* a study folder (``runs/<study>``, which records nothing): its runs ``--cases 0,5,9`` (default the
  first four) simulated again, recorded, bit for bit the runs of the table, shown the same way.

``--web`` serves Rerun's web viewer and the recording on 127.0.0.1 only (a browser on this machine,
or on another through an SSH tunnel to both ports) until Ctrl-C; without a display, ``afismc view``
does that by itself.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from afismc.errors import ConfigError, RecordError
from afismc.files import safe_name
from afismc.logs.mcap_log import read_mcap, verify
from afismc.logs.rerun_log import check_rrd, record_from_mcap, record_from_result, write_rrd, write_rrd_many
from afismc.logs.screenshot import rerun_executable
from afismc.sim.case import assemble
from afismc.sim.simulate import run_case
from afismc.studies import table as tbl
from afismc.studies.sweep import StudyPlan, data_fingerprint

STUDY_VIEW_DEFAULT = 4      # a study's runs shown when --cases is not given: 0..3
WEB_PORT = 9090             # Rerun's own defaults, when free: the page, and the recording's gRPC proxy
GRPC_PORT = 9876


def _free_port(preferred: int | None = None) -> int:
    for port in ([preferred] if preferred else []) + [0]:
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return s.getsockname()[1]
    raise OSError("no free port on 127.0.0.1")


def _case_files(folder: Path) -> dict[str, Path]:
    """A run folder's cases, in order, and their MCAPs: summary.json's list, else the MCAPs found."""
    if (folder / "summary.json").exists():
        summary = json.loads((folder / "summary.json").read_text())
        return {c["name"]: folder / f"{safe_name(c['name'])}.mcap" for c in summary.get("cases", [])}
    return {p.stem: p for p in sorted(folder.glob("*.mcap"))}


def _experiment_records(files: dict[str, Path]) -> list:
    records = []
    for name, path in files.items():
        if not path.exists():
            raise RecordError(f"{path}: missing (the run wrote no logs: run it without --no-logs)")
        records.append(record_from_mcap(read_mcap(path, streaming=verify(path) == "cut off"), str(path)))
    return records


def _study_records(folder: Path, runs: list[str] | None) -> list:
    """Runs of a study simulated again, once its manifest is checked against its own fingerprint
    and its table (each run's RMS must be the table's, bit for bit, or nothing is shown)."""
    with tbl.table_lock(folder):                 # the manifest and the table of one moment (not mid-growth)
        manifest = tbl.read_manifest(folder)
        where = folder / "study.json"
        # nothing the manifest names (a law's file) is imported before the plan is checked: its fingerprint
        # first, then every user law by an absolute path (a relative one would resolve against the folder
        # the viewer is started from).  Viewing a study imports its laws, as running it did.
        if not isinstance(manifest.get("plan"), dict) or data_fingerprint(manifest["plan"]) != manifest["fingerprint"]:
            raise ConfigError(f"{where}: its plan does not give its fingerprint (the file was edited); "
                              "the runs it describes are not the table's: rerun the study with --fresh")
        for i, cell in enumerate(manifest["plan"].get("cells", [])):
            law = str(cell.get("controller", "")) if isinstance(cell, dict) else ""
            path = law.rpartition(":")[0]
            if path.endswith(".py") and not Path(path).is_absolute():
                raise ConfigError(f"{where}: plan.cells[{i}].controller = {law!r} names a law by a relative path; "
                                  "allowed: the absolute path a study records (the manifest was not written by afismc)")
        plan = StudyPlan.from_data(manifest["plan"], manifest["experiment"], str(where))
        table = tbl.read(folder, ["run", "rms_rad"])
    table_rms = dict(zip(table.column("run").to_pylist(), table.column("rms_rad").to_pylist()))
    n_runs = plan.n_runs
    try:
        chosen = [int(r) for r in runs] if runs else list(range(min(STUDY_VIEW_DEFAULT, n_runs)))
    except ValueError:
        raise ConfigError(f"--cases: a study's runs are numbers 0..{n_runs - 1}, got {','.join(runs or [])}") from None
    records = []
    for i in chosen:
        if not 0 <= i < n_runs:
            raise ConfigError(f"--cases: {folder} has runs 0..{n_runs - 1}; got {i}")
        case = plan.case(i)                        # named "run i: <cell>#k": two cells' runs never look alike
        case = dataclasses.replace(case, name=f"run {i}: {case.name}")
        result = run_case(case)
        # the table's RMS is the online sum's, a recorded run's the arrays': equal to rounding (1e-15)
        if table_rms.get(i) is not None and not math.isclose(table_rms[i], result.metrics.get("rms_rad", math.nan),
                                                             rel_tol=1e-12):
            raise RecordError(f"{folder}: run {i} gives RMS {result.metrics.get('rms_rad')!r} rad here but "
                              f"{table_rms[i]!r} in the table: the study's table and manifest disagree")
        records.append(record_from_result(result, assemble(case).plant, plan.experiment))
    return records


def prepare(run: Path, cases: list[str] | None, workdir: Path) -> tuple[Path, str]:
    """(the .rrd to show, what it is); writes combined recordings into ``workdir``."""
    run = Path(run)
    if cases and len(set(cases)) != len(cases):
        twice = next(c for c in cases if cases.count(c) > 1)
        raise ConfigError(f"--cases: {twice!r} is named twice; allowed: each case or run once")
    if run.is_file() and run.suffix == ".rrd":
        check_rrd(run)
        return run, str(run)
    if run.is_file() and run.suffix == ".mcap":
        rec = record_from_mcap(read_mcap(run, streaming=verify(run) == "cut off"), str(run))
        return write_rrd(rec, workdir / f"{run.stem}.rrd"), f"{run} (rebuilt from the record)"
    if run.is_dir() and (run / "study.json").exists():
        records = _study_records(run, cases)
        return (write_rrd_many(records, workdir / "study.rrd", run.name),
                f"{run}: runs {', '.join(r.title.split('/')[-1] for r in records)} (simulated again, recorded)")
    if run.is_dir():
        files = _case_files(run)
        if not files:
            raise ConfigError(f"{run}: not a run folder (no summary.json, study.json or .mcap files)")
        if cases:
            unknown = [c for c in cases if c not in files]
            if unknown:
                raise ConfigError(f"--cases: {run} has no case {unknown[0]!r}; allowed: "
                                  + ", ".join(map(repr, files)))
            files = {c: files[c] for c in cases}
        if len(files) == 1:
            (name, mcap), = files.items()
            single = mcap.with_suffix(".rrd")
            if single.exists():
                check_rrd(single)
                return single, str(single)
            records = _experiment_records(files)
            return write_rrd(records[0], workdir / single.name), f"{mcap} (rebuilt from the record)"
        records = _experiment_records(files)
        return (write_rrd_many(records, workdir / "cases.rrd", run.name),
                f"{run}: {len(records)} cases side by side ({', '.join(files)})")
    raise ConfigError(f"{run}: expected a run folder, an .rrd or an .mcap file")


@dataclass
class WebViewer:
    """A running ``rerun --serve-web`` bound to 127.0.0.1."""
    process: subprocess.Popen
    web_port: int
    grpc_port: int

    @property
    def url(self) -> str:
        proxy = urllib.parse.quote(f"rerun+http://127.0.0.1:{self.grpc_port}/proxy", safe="")
        return f"http://127.0.0.1:{self.web_port}/?url={proxy}"

    def stop(self) -> None:
        """Stop the viewer and whatever it started (its own process group: rerun's launcher runs the
        viewer binary as a child)."""
        try:
            os.killpg(self.process.pid, signal.SIGTERM)
        except ProcessLookupError:
            return
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()
        try:
            os.killpg(self.process.pid, signal.SIGKILL)   # a child that outlived the launcher
        except ProcessLookupError:
            pass


def rerun_binary() -> str:
    """Rerun's viewer binary itself (rerun-sdk's ``rerun`` command is a Python launcher that runs it
    as a child, which would outlive a killed launcher); the launcher where the binary is not found."""
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).with_name("rerun")
        if binary.is_file() and os.access(binary, os.X_OK):
            return str(binary)
    except ImportError:
        pass
    return rerun_executable()


def _die_with_parent() -> None:
    """In the viewer's process before it starts: Linux kills it when afismc dies, even by SIGKILL
    (``prctl(PR_SET_PDEATHSIG, SIGKILL)``); elsewhere a no-op."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)   # 1 = PR_SET_PDEATHSIG


def serve_web(rrd: Path, web_port: int = WEB_PORT, log: Path | None = None, timeout_s: float = 60.0) -> WebViewer:
    """Start Rerun's web viewer serving ``rrd`` on 127.0.0.1 (``web_port``, or a free port if it is
    taken); returns once the page answers.  Rerun's own messages go to ``log`` (default: nowhere)."""
    web = _free_port(web_port)
    grpc = _free_port(GRPC_PORT if GRPC_PORT != web else None)
    with open(log or os.devnull, "wb") as err:
        proc = subprocess.Popen([rerun_binary(), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port",
                                 str(web), "--port", str(grpc), str(rrd)], stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True,      # Ctrl-C reaches us, and we stop it
                                preexec_fn=_die_with_parent)
    viewer = WebViewer(proc, web, grpc)
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if proc.poll() is not None:
            said = log.read_text(errors="replace")[-500:] if log else ""
            raise RecordError(f"{rrd}: Rerun's web viewer exited with status {proc.returncode}: {said}")
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2) as r:
                if r.status == 200:
                    return viewer
        except OSError:
            time.sleep(0.2)
    viewer.stop()
    raise RecordError(f"{rrd}: Rerun's web viewer did not answer on 127.0.0.1:{web} within {timeout_s:g} s")


def tunnel_hint(viewer: WebViewer) -> str:
    host = socket.gethostname()
    return (f"ssh -N -L {viewer.web_port}:127.0.0.1:{viewer.web_port} -L {viewer.grpc_port}:127.0.0.1:"
            f"{viewer.grpc_port} you@{host}")


def native(rrd: Path) -> int:
    """Rerun's native viewer on ``rrd`` (needs a display); returns its exit status."""
    return subprocess.call([rerun_executable(), str(rrd)])


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform == "darwin"


def remove(workdir: Path) -> None:
    shutil.rmtree(workdir, ignore_errors=True)
