"""MCAP record and Rerun recording: read back, crash behaviour, rebuild from the MCAP alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from helpers import ramp_uncertain_case
from rrd_read import rrd_rows, rrd_values

from afismc.config import to_dict
from afismc.logs import pbwire
from afismc.logs.mcap_log import McapSink, read_mcap
from afismc.logs.rerun_log import RerunSink, record_from_result, rrd_from_mcap, write_rrd
from afismc.logs.screenshot import rerun_executable
from afismc.sim.case import case_from_dict
from afismc.sim.plant import Plant
from afismc.sim.simulate import run_case

# its module fixtures are built once, on one xdist worker (make test: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("logs")

ROOT = Path(__file__).resolve().parents[1]
RERUN = rerun_executable()


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    out = tmp_path_factory.mktemp("logs")
    exp, case = ramp_uncertain_case()
    mc = McapSink(out / "run.mcap", exp.name, exp.path, exp.source_text)
    rs = RerunSink(out / "run.rrd", exp.name)
    res = run_case(case, sinks=(mc, rs))
    assert res.ok
    return exp, case, res, out


@pytest.mark.parametrize("streaming", [False, True])
def test_mcap_reads_back_every_step(logged, streaming):
    _, case, res, out = logged
    run = read_mcap(out / "run.mcap", streaming=streaming)
    assert run.complete and run.status == "ok"
    assert run.message_counts == {t: case.n_steps for t in ("/joint_states", "/tf", "/reference", "/control")}
    for k, v in res.signals.items():            # every recorded signal is in the MCAP, exactly
        assert run.signals[k].reshape(v.shape).tobytes() == v.tobytes(), k
    assert run.t_s.tobytes() == res.t_s.tobytes()
    e = res.signals["q_rad"] - res.signals["q_des_rad"]
    assert np.array_equal(run.signals["e_rad"], e)


def test_mcap_metadata_gives_back_the_config(logged):
    exp, case, _, out = logged
    run = read_mcap(out / "run.mcap")
    meta = run.metadata["afismc.run"]
    assert json.loads(meta["config"]) == to_dict(case)
    assert case_from_dict({}, run.config) == case          # exactly what ran
    assert meta["seed"] == str(case.seed) and meta["experiment"] == exp.name
    for key in ("afismc_version", "mujoco_version", "numpy_version", "scikit_fuzzy_version",
                "git_commit", "platform"):
        assert meta[key] and meta[key] != "not installed", key
    assert meta["mujoco_version"] == mujoco.__version__


def test_mcap_attachments_are_the_model_that_ran(logged):
    exp, case, _, out = logged
    run = read_mcap(out / "run.mcap")
    assert run.attachments["ramp_uncertain.toml"].decode() == exp.source_text
    m = mujoco.MjModel.from_xml_string(run.attachments["plant.xml"].decode())
    # the plant that ran had its masses drawn: rebuild it from the same case
    from afismc.sim.case import draw, plant_options
    ran = Plant(plant_options(case, draw(case, 3)), case.control_period_s).model
    for attr in ("nq", "nv", "nu", "nbody", "ngeom", "njnt"):
        assert getattr(m, attr) == getattr(ran, attr), attr
    np.testing.assert_allclose(m.body_mass, ran.body_mass, rtol=1e-12, atol=0)
    np.testing.assert_allclose(m.body_inertia, ran.body_inertia, rtol=1e-12, atol=0)
    assert not np.allclose(ran.body_mass[1:], 1.0)      # the draw did change the masses


def test_wire_encoding_equals_protobuf_serializer(logged):
    """Our block encoder's messages parse, with protobuf's own runtime, to the logged values; the
    afismc messages (packed doubles) are byte for byte what protobuf's serializer writes."""
    _, _, res, out = logged
    from mcap.reader import make_reader
    with open(out / "run.mcap", "rb") as f:
        reader = make_reader(f)
        msgs = {}
        for schema, channel, msg in reader.iter_messages():
            if msg.log_time == 123_000_000:
                msgs[channel.topic] = (schema, msg.data)
    cls = {t: pbwire.message_class_from_schema(s.name, s.data) for t, (s, _) in msgs.items()}
    parsed = {t: cls[t].FromString(d) for t, (_, d) in msgs.items()}
    for topic in ("/reference", "/control"):
        assert parsed[topic].SerializeToString() == msgs[topic][1], topic
    sig = {k: v[123] for k, v in res.signals.items()}
    assert list(parsed["/control"].ctrl_s) == list(sig["ctrl_s"])
    assert list(parsed["/reference"].tip_des_m) == list(sig["tip_des_m"])
    expected = cls["/joint_states"]()
    expected.timestamp.nanos = 123_000_000
    for j, name in enumerate(["j1", "j2", "j3"]):
        expected.joints.add(name=name, position=sig["q_rad"][j], velocity=sig["dq_rad_s"][j],
                            effort=sig["tau_applied_nm"][j])
    assert parsed["/joint_states"] == expected
    tf = parsed["/tf"].transforms
    assert [x.child_frame_id for x in tf] == ["link1", "link2", "link3"]
    assert all(x.parent_frame_id == "world" and x.timestamp.nanos == 123_000_000 for x in tf)
    assert [tf[2].rotation.w, tf[2].rotation.x, tf[2].rotation.y, tf[2].rotation.z] == list(sig["body_quat_wxyz"][2])
    assert [tf[1].translation.x, tf[1].translation.y, tf[1].translation.z] == list(sig["body_pos_m"][1])


_KILL_SCRIPT = r"""
import dataclasses, os, signal, sys
from pathlib import Path
sys.path[:0] = [{root!r}, {root!r} + "/tests"]
from helpers import ramp_uncertain_case
from afismc.sim.simulate import run_case
from afismc.logs.mcap_log import McapSink

class KilledAt(McapSink):
    def write(self, k0, k1, t, signals):
        super().write(k0, k1, t, signals)
        if k1 >= {kill_at}:
            os.kill(os.getpid(), signal.SIGKILL)      # no footer, no summary, no close

exp, case = ramp_uncertain_case(duration_s=6.0)
run_case(case, sinks=(KilledAt(Path({path!r}), exp.name, exp.path, exp.source_text),))
"""


def test_sigkilled_writer_loses_nothing_it_was_handed(tmp_path):
    path = tmp_path / "killed.mcap"
    kill_at = 3500
    proc = subprocess.run([sys.executable, "-c", _KILL_SCRIPT.format(root=str(ROOT), kill_at=kill_at,
                                                                      path=str(path))],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == -9, proc.stderr[-2000:]
    assert not path.exists()                              # nothing under the final name claims a whole run
    [path] = tmp_path.glob(f".{path.name}.*.partial")    # what was written is here (a name of its own)
    with pytest.raises(Exception):
        read_mcap(path)                                   # the indexed reader needs the footer
    run = read_mcap(path, streaming=True)
    assert not run.complete and run.status == "running"   # cut off: never marked ok or failed
    assert "plant.xml" in run.attachments and "config" in run.metadata["afismc.run"]
    n = min(run.message_counts.values())
    assert n == kill_at, n                                # every block handed over was flushed
    ref = run_case(ramp_uncertain_case(duration_s=6.0)[1])              # the same case, run to the end
    for k in ("q_rad", "tau_cmd_nm", "ctrl_s"):
        assert run.signals[k].tobytes() == ref.signals[k][:n].tobytes(), k


_PROGRESS_SCRIPT = r"""
import sys, time
from pathlib import Path
sys.path[:0] = [{root!r}, {root!r} + "/tests"]
from helpers import ramp_uncertain_case
from afismc.sim.simulate import run_case
from afismc.logs.mcap_log import McapSink

class SlowSink:                              # a writer slower than the loop (a busy disk, a big arm)
    def open(self, *a): pass
    def write(self, *a): time.sleep(0.05)
    def close(self, result): pass

exp, case = ramp_uncertain_case(duration_s=30.0)
def progress(k, n):
    print(k, flush=True)                     # block [.., k) has been handed over
run_case(case, sinks=(SlowSink(), McapSink(Path({path!r}), exp.name, exp.path, exp.source_text)),
         progress=progress, flush_every=500)
"""


@pytest.mark.slow   # (make test-long: four fresh processes killed; the kill inside the writer stays here)
def test_a_kill_at_any_moment_loses_at_most_the_last_block_handed_over(tmp_path):
    """SIGKILL from outside at random moments (as a user's kill or the OOM killer does): the
    ``.partial`` MCAP holds every tick handed over but the last block (500 ticks, 0.5 s), whatever
    the writer's speed (here slower than the loop). Without the handshake in SinkWriter it lost
    two blocks (12 of 16 kills in the campaign; the first kill here)."""
    import random
    import signal
    import time

    rng = random.Random(5)
    for i in range(4):
        path = tmp_path / f"k{i}.mcap"
        proc = subprocess.Popen([sys.executable, "-c", _PROGRESS_SCRIPT.format(root=str(ROOT), path=str(path))],
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        handed, stop_after = 0, rng.randint(2, 12)
        for _ in range(stop_after):
            handed = int(proc.stdout.readline())
        time.sleep(rng.uniform(0.0, 0.05))      # anywhere within the next block
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
        [partial] = tmp_path.glob(f".{path.name}.*.partial")
        n = min(read_mcap(partial, streaming=True).message_counts.values())
        assert n >= handed - 500, (i, handed, n)


def test_divergence_leaves_a_finished_mcap_marked_failed(tmp_path):
    raw = {"name": "d", "controller": "pid", "duration_s": 5.0,
           "controller_params": {"kp_nm_per_rad": [0.0], "kd_nm_s_per_rad": [0.0], "ki_nm_per_rad_s": [0.0],
                                 "gravity_compensation": False},
           "plant": {"max_joint_speed_rad_s": 3.0}}
    case = case_from_dict({}, raw)
    res = run_case(case, sinks=(McapSink(tmp_path / "d.mcap"),))
    assert not res.ok
    run = read_mcap(tmp_path / "d.mcap")                  # indexed read: the file was finished
    assert run.status == "failed" and "diverged at t =" in run.statuses[-1]["error"]
    assert [s["status"] for s in run.statuses] == ["running", "failed"]
    n = len(res.t_s)
    assert 0 < n < case.n_steps and set(run.message_counts.values()) == {n}
    assert run.signals["q_rad"].tobytes() == res.signals["q_rad"].tobytes()


def test_rrd_has_the_arm_the_plots_and_one_row_per_step(logged):
    _, case, res, out = logged
    rows = rrd_rows(out / "run.rrd")
    N = case.n_steps
    for body in ("link1", "link2", "link3"):
        assert rows[f"/world/{body}"] == N                     # a pose per step
        assert f"/world/{body}/{body}_geom" in rows            # its MuJoCo geom
    assert "/world/static/base" in rows and "/world/tip/reference" in rows
    assert rows["/world/tip/actual"] == N
    for j in ("j1", "j2", "j3"):
        for ent in (f"/plots/q/{j}/q", f"/plots/q/{j}/q_d", f"/plots/e/{j}", f"/plots/tau/{j}/tau",
                    f"/plots/tau/{j}/nominal", f"/plots/tau/{j}/switching", f"/plots/s/{j}",
                    f"/plots/gains/{j}/kp", f"/plots/gains/{j}/ki"):
            assert rows[ent] == N, ent
    np.testing.assert_array_equal(rrd_values(out / "run.rrd", "/plots/s/j2"), res.signals["ctrl_s"][:, 1])
    verify = subprocess.run([RERUN, "rrd", "verify", str(out / "run.rrd")], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr[-2000:]


def test_rrd_rebuilt_from_mcap_alone_equals_the_in_run_one(logged, tmp_path):
    _, _, res, out = logged
    rebuilt, what = rrd_from_mcap(out / "run.mcap", tmp_path / "rebuilt.rrd")
    assert what.startswith("all ")
    same = subprocess.run([RERUN, "rrd", "compare", "--unordered", str(out / "run.rrd"), str(rebuilt)],
                          capture_output=True, text=True)
    assert same.returncode == 0, same.stdout[-2000:] + same.stderr[-2000:]
    # and the comparison does see a difference of one sample
    plant = Plant(case_from_dict({}, to_dict(res.case)).plant, res.case.control_period_s)
    rec = record_from_result(res, plant, "ramp_uncertain")
    rec.signals = {k: v.copy() for k, v in rec.signals.items()}
    rec.signals["ctrl_s"][100, 0] += 1e-9
    write_rrd(rec, tmp_path / "changed.rrd")
    diff = subprocess.run([RERUN, "rrd", "compare", "--unordered", str(out / "run.rrd"),
                           str(tmp_path / "changed.rrd")], capture_output=True, text=True)
    assert diff.returncode != 0


def test_rerun_opens_the_mcap_and_decodes_the_channels(logged, tmp_path):
    _, case, _, out = logged
    dst = tmp_path / "converted.rrd"
    conv = subprocess.run([RERUN, "mcap", "convert", str(out / "run.mcap"), "-o", str(dst)],
                          capture_output=True, text=True, timeout=120)
    assert conv.returncode == 0, conv.stderr[-2000:]
    rows = rrd_rows(dst)
    # Foxglove FrameTransforms become Rerun transforms (one row per body per step); the others
    # are decoded from their protobuf schemas (not raw blobs)
    assert rows["/tf"] == 3 * case.n_steps
    for topic in ("/joint_states", "/reference", "/control"):
        assert rows[topic] >= case.n_steps, topic
    printed = subprocess.run([RERUN, "rrd", "print", str(dst)], capture_output=True, text=True).stdout
    assert "foxglove.JointStates:message" in printed and "afismc.Control:message" in printed


def test_cli_rrd_and_view(logged, tmp_path):
    from click.testing import CliRunner

    from afismc.apps.cli import main
    _, _, _, out = logged
    r = CliRunner().invoke(main, ["rrd", str(out / "run.mcap"), "-o", str(tmp_path / "cli.rrd")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "cli.rrd").stat().st_size > 10_000
    v = CliRunner().invoke(main, ["view", "--print-only", str(out)])
    assert v.exit_code == 0 and "run.rrd" in v.output and "rerun" in v.output
    bad = tmp_path / "notes.txt"
    bad.write_text("x")
    v = CliRunner().invoke(main, ["view", str(bad)])
    assert v.exit_code == 2 and "expected a run folder" in v.output


def test_a_record_becomes_a_ros2_bag_that_mcap_ros2_decodes(logged, tmp_path):
    """``afismc ros2``: the ros2 profile, sensor_msgs/msg/JointState in CDR, decoded by
    mcap-ros2-support into the run's own q, dq, applied and commanded torque and q_des, each
    stamp the simulated time; a file that is not a record is exit 2."""
    from click.testing import CliRunner
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from afismc.apps.cli import main
    from afismc.signals import DQ_RAD_S, Q_DES_RAD, Q_RAD, TAU_APPLIED_NM, TAU_CMD_NM
    _, _, res, out = logged
    bag = tmp_path / "run.bag.mcap"
    r = CliRunner().invoke(main, ["ros2", str(out / "run.mcap"), "-o", str(bag)])
    assert r.exit_code == 0, r.output
    got: dict[str, list] = {}
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        types = {s.name for s in reader.get_summary().schemas.values()}
        assert types == {"sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray"}
        for _, channel, msg, ros in reader.iter_decoded_messages():
            got.setdefault(channel.topic, []).append(ros)
    states, ref, cmd = got["/joint_states"], got["/reference/joint_states"], got["/control/tau_cmd"]
    assert len(states) == len(ref) == len(cmd) == len(res.t_s)
    assert list(states[0].name) == ["j1", "j2", "j3"]
    for key, value in ((Q_RAD, [m.position for m in states]), (DQ_RAD_S, [m.velocity for m in states]),
                       (TAU_APPLIED_NM, [m.effort for m in states]), (Q_DES_RAD, [m.position for m in ref]),
                       (TAU_CMD_NM, [m.data for m in cmd])):
        np.testing.assert_array_equal(np.array(value), res.signals[key], err_msg=key)
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in states])
    np.testing.assert_allclose(stamps, res.t_s, rtol=0, atol=1e-9)
    bad = tmp_path / "other.mcap"
    bad.write_bytes(b"not an mcap")
    r = CliRunner().invoke(main, ["ros2", str(bad)])
    assert r.exit_code == 2 and not (tmp_path / "other.ros2.mcap").exists(), r.output


_ICD = Path("/usr/share/vulkan/icd.d/lvp_icd.x86_64.json")


@pytest.mark.skipif(not _ICD.exists(), reason="no software Vulkan driver: `make vulkan` installs Mesa's")
def test_headless_viewer_screenshot_shows_something(logged, tmp_path):
    from matplotlib.image import imread

    from afismc.logs.screenshot import screenshot
    _, _, _, out = logged
    png = screenshot(out / "run.rrd", tmp_path / "shot.png", time_s=2.0)
    img = imread(png)
    assert img.shape[0] >= 600 and img.shape[1] >= 800
    assert img[..., :3].std() > 0.05          # not a blank frame


def test_vectorised_timestamps_match_the_scalar_encoding():
    from afismc.logs import pbwire

    t = np.concatenate([np.arange(0, 3_000_000_000, 1_000_000), [127, 128, 16384, 2**21, 2**28, 10**9 - 1],
                        np.arange(5) * 10**9])
    rows = []
    for a, b, ts in pbwire.timestamp_field_runs(t):
        rows += [r.tobytes() for r in ts]
        assert b - a == len(ts)
    assert rows == [pbwire.length_delimited(1, pbwire.timestamp(int(x))) for x in t]


def _binary_stl(path, tris):
    import struct
    with open(path, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", len(tris)))
        for tri in tris:
            f.write(struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *v) for v in tri) + b"\0\0")


def test_an_arm_with_mesh_files_runs_draws_its_meshes_and_can_be_viewed(tmp_path):
    """An arm whose geoms are meshes in a folder beside its MJCF (meshdir relative to the file, as
    robosuite's and Menagerie's arms ship), run from another folder: every case runs and is drawn
    (the .rrd was compiled from the MJCF text, so the mesh path resolved against the working folder:
    exit 2 after the first case), its mesh geoms as Rerun meshes (they were skipped); and the
    MCAPs, whose plant.xml names the mesh file, are still viewed (bodies, path and plots; geoms not
    compiled from a record that names files)."""
    import subprocess
    import sys

    from rerun.chunk import RrdReader

    (tmp_path / "arm" / "meshes").mkdir(parents=True)
    p = [(0, -0.02, -0.02), (0.3, -0.02, -0.02), (0, 0.03, -0.02), (0, -0.02, 0.03)]
    _binary_stl(tmp_path / "arm" / "meshes" / "link.stl",
                [(p[0], p[2], p[1]), (p[0], p[1], p[3]), (p[0], p[3], p[2]), (p[1], p[2], p[3])])
    (tmp_path / "arm" / "arm.xml").write_text(
        '<mujoco model="mesharm"><compiler meshdir="meshes"/><option timestep="0.001"><flag contact="disable"/>'
        '</option><asset><mesh name="link" file="link.stl"/></asset><worldbody><body name="a">'
        '<joint name="q1" type="hinge" axis="0 1 0"/><inertial pos="0.15 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>'
        '<geom type="mesh" mesh="link" contype="0" conaffinity="0"/><body name="b" pos="0.3 0 0">'
        '<joint name="q2" type="hinge" axis="0 1 0"/><inertial pos="0.1 0 0" mass="0.5" diaginertia="0.005 0.005 '
        '0.005"/><geom type="mesh" mesh="link" contype="0" conaffinity="0"/><site name="tool" pos="0.3 0 0"/></body>'
        '</body></worldbody><actuator><motor name="m1" joint="q1" ctrlrange="-50 50"/>'
        '<motor name="m2" joint="q2" ctrlrange="-50 50"/></actuator></mujoco>')
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "mesh.toml").write_text(
        '[defaults]\nduration_s = 0.1\nbelief = "mujoco"\n[defaults.plant]\nmjcf = "../arm/arm.xml"\n'
        'tool_site = "tool"\n[defaults.reference]\nkind = "sine"\namplitude_rad = [0.2]\n'
        '[[cases]]\nname = "ismc"\ncontroller = "ismc"\n[[cases]]\nname = "ctc"\ncontroller = "ctc"\n')
    cli = [sys.executable, "-m", "afismc.apps.cli"]
    r = subprocess.run(cli + ["run", "mesh.toml", "--out", "runs", "--no-plots"], cwd=tmp_path / "elsewhere",
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    out = tmp_path / "elsewhere" / "runs" / "mesh"
    for case in ("ismc", "ctc"):
        meshes = {c.entity_path for c in RrdReader(str(out / f"{case}.rrd")).store().stream().to_chunks()
                  if "Mesh3D:vertex_positions" in c.to_record_batch().schema.names}
        assert meshes == {"/world/a/geom0", "/world/b/geom1"}, (case, meshes)
    v = subprocess.run(cli + ["view", "--print-only", str(out)], cwd=tmp_path, capture_output=True, text=True,
                       timeout=600)
    assert v.returncode == 0 and "2 cases side by side" in v.stdout, (v.stdout + v.stderr)[-3000:]
