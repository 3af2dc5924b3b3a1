"""Studies on a Ray cluster: each chunk of runs is one Ray task (one CPU, one thread), retried when
its worker dies; the driver writes the table as chunks come back (:func:`afismc.studies.study.run_plan`).

Every run of a chunk is the same compiled tick on its own draws, so a chunk's rows do not depend
on where it ran: the table equals the local engine's bit for bit (tested on a two-node cluster
with a worker killed mid-study).  Progress crosses processes through a small actor the tasks add
their simulated ticks to, so the command line shows one bar with an ETA as for local runs.

When to use which (measured by ``make bench``, bench/results.md): the local engine is the default
and as fast on one machine; Ray pays seconds to start and memory per worker, and pays off when a
study spans machines (``--address`` of a running cluster, e.g. ``ray start --head`` on one machine and
``ray start --address HEAD:6379`` on the others, all with afismc installed in the same place).
Before any chunk starts, one probe per node loads every controller of the study there
(:func:`check_nodes`): a node without afismc or without a user's law file is refused by name, not
found out chunk by chunk.
"""

from __future__ import annotations

import os

import ray

from afismc import interrupts
from afismc.errors import ConfigError
from afismc.sim.simulate import run_batch
from afismc.studies.sweep import StudyPlan, file_digests


@ray.remote(num_cpus=0)
class _Progress:
    """Ticks simulated so far by every task of a study."""

    def __init__(self):
        self.ticks = 0

    def add(self, ticks: int) -> None:
        self.ticks += ticks

    def total(self) -> int:
        return self.ticks


@ray.remote(num_cpus=1, max_retries=5, retry_exceptions=False)
def _run_chunk(plan: StudyPlan, runs: list[int], progress, pid_log: str | None = None):
    """One chunk's runs on this worker, one thread; reports ticks to ``progress`` as it goes."""
    if pid_log:
        with open(pid_log, "a") as f:
            f.write(f"{os.getpid()}\n")
    last = [0]

    def tick(k, n):
        if k - last[0] >= 20_000 or k == n:
            progress.add.remote(k - last[0])
            last[0] = k

    try:
        return run_batch([plan.case(i) for i in runs], threads=1, progress=tick)
    except ConfigError as exc:                  # the driver prints it as one line (remote_failure)
        raise ConfigError(f"node {ray.util.get_node_ip_address()} (pid {os.getpid()}): {exc}") from None


@ray.remote(num_cpus=0, max_retries=0)
def _probe(controllers: list[str], files: dict[str, str] | None = None) -> str | None:
    """Load every controller of a study on this node and hash the user's files it names: None, or
    why one cannot be loaded here or a file here is not the one the study was planned with."""
    import hashlib
    import socket

    from afismc.controllers import controller_class

    for path, digest in (files or {}).items():
        if digest == "missing":                        # not here either: the controller's load says why
            continue
        try:
            here = hashlib.sha256(open(path, "rb").read()).hexdigest()
        except OSError as exc:
            return f"{socket.gethostname()}: file {path}: {exc.strerror or exc}"
        if here != digest:
            return f"{socket.gethostname()}: file {path} has other contents than the driver's"
    for name in controllers:
        try:
            controller_class(name)
        except Exception as exc:
            return f"{socket.gethostname()}: controller {name!r}: {exc}"
    return None


def check_nodes(plan: StudyPlan, timeout_s: float = 120.0) -> None:
    """Every controller of ``plan`` loads on every node of the cluster that can run a chunk, and
    every user file it names has there the contents it has here, or a
    ConfigError names the node and the reason before any chunk starts (a law named by a file is
    imported by its absolute path, so that file must be there on every machine)."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    names = sorted({c.controller for c in plan.cells})
    nodes = [n for n in ray.nodes() if n.get("Alive") and n.get("Resources", {}).get("CPU", 0) > 0]
    probes = {_probe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False))
              .remote(names, file_digests(plan.cells)):
              n.get("NodeManagerAddress", n["NodeID"]) for n in nodes}
    for ref, node in probes.items():
        try:
            why = ray.get(ref, timeout=timeout_s)
        except Exception as exc:                  # afismc itself does not import there, or no answer
            why = f"{node}: {type(exc).__name__}: {str(exc).strip().splitlines()[-1] if str(exc).strip() else ''}"
        if why:
            raise ConfigError(f"the study cannot run on this Ray cluster: node {why}; every node needs afismc and "
                              "each law's file at the same path (or its package installed); allowed without that: "
                              "--engine local")


#: the watchdog of a local Ray instance (a process of its own, so that it outlives a killed
#: driver): while the driver lives it notes the driver's descendants whose command line names Ray
#: (its head processes and workers) with their start times every half second; once the driver is
#: gone it stops those still alive with the same start time, so a
#: SIGKILL of afismc leaves no Ray process of its own behind.  Written here because Ray offers no
#: way to tie the processes ray.init starts to the driver's life.
_WATCHDOG = r"""
import os, signal, sys, time
driver = int(sys.argv[1])
def start(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[19]
    except OSError:
        return None
def children(pid):
    out = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(c) for c in f.read().split()]
    except OSError:
        pass
    return out
known = {}
while start(driver) is not None:
    todo = children(driver)
    while todo:
        pid = todo.pop()
        if pid != os.getpid() and pid not in known:
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    ours = b"ray" in f.read()             # Ray's head processes and its workers only
            except OSError:
                ours = False
            known[pid] = start(pid) if ours else None
            todo += children(pid)
    time.sleep(0.5)
for sig in (signal.SIGTERM, signal.SIGKILL):
    for pid, st in known.items():
        if st is not None and start(pid) == st:
            try:
                os.kill(pid, sig)
            except OSError:
                pass
    time.sleep(2.0)
"""


def _watch_local_instance() -> None:
    """Start the watchdog (:data:`_WATCHDOG`) of a local Ray instance this driver started (Linux)."""
    import subprocess
    import sys

    if sys.platform.startswith("linux"):
        subprocess.Popen([sys.executable, "-c", _WATCHDOG, str(os.getpid())], start_new_session=True,
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


#: how long an address may take to answer before the study is refused, s
CONNECT_TIMEOUT_S = 30.0


def remote_failure(exc: BaseException, chunk: int) -> BaseException:
    """A chunk's failure on a Ray worker as one line: the chunk, and for a ConfigError (a user's law
    or file: exit 2) the node and process it names (:func:`_run_chunk`) with its message; anything
    else is a RuntimeError of the cause's type and first line with the remote traceback kept as
    its note (Ray's own form is that traceback in ANSI colours)."""
    cause = getattr(exc, "cause", None) or exc
    first = next((x.strip() for x in str(cause).splitlines() if x.strip()), "")
    if isinstance(cause, ConfigError):          # the chunk named its node (_run_chunk)
        return ConfigError(f"chunk {chunk}, on {first}")
    line = f"chunk {chunk}: {type(cause).__name__}: {first}"
    out = RuntimeError(line)
    out.add_note(getattr(exc, "traceback_str", "") or "")
    return out


def _get(ref, chunk: int):
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:
        raise remote_failure(exc, chunk) from None


def check_address(address: str | None, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """A cluster address that answers within ``timeout_s`` (s), or a ConfigError naming it (Ray
    itself waits for an unreachable head without end, printing warnings)."""
    import socket

    if address in (None, "auto", "local"):
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--address {address}: allowed: host:port, ray://host:port, auto or local")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ConfigError(f"--address {address}: nothing answers at {host}:{port} within {timeout_s:g} s "
                          f"({exc.strerror or exc}); start the cluster, or run without --address") from None


class RayRunner:
    """The Ray engine for :func:`afismc.studies.study.run_plan` (``runner=RayRunner(address)``).

    Args:
        address: a running cluster's address; None starts a local Ray instance (and stops it after).
        num_cpus: CPUs of a local instance (default: every core).
        pid_log: if given, every task appends its worker's pid to this file (for fault tests).
    """

    engine = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None, pid_log: str | None = None):
        self.address = address
        self.num_cpus = num_cpus
        self.pid_log = pid_log
        self.startup_s = 0.0

    def __call__(self, plan: StudyPlan, chunks, on_chunk, tick=None) -> None:
        import time

        t0 = time.perf_counter()
        started_here = not ray.is_initialized()
        if started_here:
            check_address(self.address)
            try:
                # without --address: a new local instance of our own ("local"), never a cluster named in
                # Ray's ray_current_cluster file (a stale one made ray.init(address=None) retry for ever)
                ray.init(address=self.address or "local", num_cpus=None if self.address else self.num_cpus,
                         include_dashboard=False, log_to_driver=False, configure_logging=False)
            except Exception as exc:            # Ray's errors for an address it cannot use
                what = f"--address {self.address}: Ray cannot connect" if self.address else \
                    "--engine ray: Ray cannot start a local instance"
                raise ConfigError(f"{what}: {type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
            if self.address is None:
                _watch_local_instance()
        try:
            check_nodes(plan)
            self.startup_s = time.perf_counter() - t0
            progress = _Progress.remote()  # type: ignore[attr-defined]  # (ray.remote adds it)
            plan_ref = ray.put(plan)
            refs = {_run_chunk.remote(plan_ref, list(runs), progress, self.pid_log): j for j, runs in chunks}
            pending = list(refs)
            done_ticks = 0
            while pending:
                try:
                    interrupts.check()
                except interrupts.Interrupted:
                    for ref in pending:             # queued chunks never start; running ones stop
                        ray.cancel(ref)
                    raise
                done, pending = ray.wait(pending, num_returns=1, timeout=0.5)
                for ref in done:
                    j = refs[ref]
                    res = _get(ref, j)
                    done_ticks += sum(c.n_steps for c in res.cases)
                    on_chunk(j, res)
                if tick is not None:
                    in_flight = max(0, ray.get(progress.total.remote()) - done_ticks)
                    tick(in_flight)
        finally:
            if started_here:
                ray.shutdown()
