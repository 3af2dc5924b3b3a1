"""A run's record as a ROS 2 bag: an MCAP with the ``ros2`` profile and CDR messages, which
``ros2 bag info`` / ``ros2 bag play`` (rosbag2's MCAP storage) and Foxglove read.

Written from the run's own MCAP (:func:`afismc.logs.mcap_log.read_mcap`), after the run, by
``mcap-ros2-support``'s writer (its CDR encoder, from the message definitions below):

=========================  ===========================  =============================================
topic                      type                         content
=========================  ===========================  =============================================
``/joint_states``          ``sensor_msgs/msg/JointState``  name = MJCF joint, position rad, velocity
                                                         rad/s, effort = torque applied N m
``/reference/joint_states`` ``sensor_msgs/msg/JointState``  q_des rad, dq_des rad/s (no effort)
``/control/tau_cmd``       ``std_msgs/msg/Float64MultiArray``  the commanded torque, N m, per joint
=========================  ===========================  =============================================

Each message's ``header.stamp`` and ``log_time`` are the simulated time from t = 0 (a bag of a
simulation starts at 0, as a bag recorded with ``use_sim_time`` does).  The record's
``afismc.run`` metadata and ``plant.xml`` attachment are copied, so the bag says what ran.
Written here because no library converts one MCAP profile into another; the encoding itself is
mcap-ros2-support's.
"""

from __future__ import annotations

from pathlib import Path

from afismc.errors import OutputError, RecordError
from afismc.files import atomic
from afismc.signals import DQ_DES_RAD_S, DQ_RAD_S, Q_DES_RAD, Q_RAD, TAU_APPLIED_NM, TAU_CMD_NM

_SEP = "\n" + "=" * 80 + "\n"

#: ROS 2's message definitions (rosidl's .msg text, dependencies after the separator as rosbag2
#: stores them), exactly as sensor_msgs, std_msgs and builtin_interfaces define them
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
JOINT_STATE = ("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
               + _SEP + _HEADER + _SEP + _TIME)
FLOAT64_MULTI_ARRAY = (
    "std_msgs/MultiArrayLayout layout\nfloat64[] data\n" + _SEP
    + "MSG: std_msgs/MultiArrayLayout\nstd_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n" + _SEP
    + "MSG: std_msgs/MultiArrayDimension\nstring label\nuint32 size\nuint32 stride\n")

#: the topics a bag holds, for the reader and the tests
TOPICS = ("/joint_states", "/reference/joint_states", "/control/tau_cmd")


def ros2_from_mcap(mcap_file: str | Path, out_file: str | Path | None = None) -> tuple[Path, str]:
    """Write ``mcap_file`` (an afismc run record, finished or cut off) as a ROS 2 bag at
    ``out_file`` (default: ``<case>.ros2.mcap`` beside it), whole or not at all; returns (path,
    what was read).  A file that is not an afismc record is a :class:`RecordError`."""
    from mcap_ros2.writer import Writer

    from afismc.logs.mcap_log import read_mcap

    mcap_file = Path(mcap_file)
    run = read_mcap(mcap_file, streaming=True)
    out = Path(out_file) if out_file is not None else mcap_file.with_suffix(".ros2.mcap")
    if out.resolve() == mcap_file.resolve():
        raise OutputError(f"{out}: is the record itself; give another --out")
    need = (Q_RAD, DQ_RAD_S, TAU_APPLIED_NM, Q_DES_RAD, DQ_DES_RAD_S, TAU_CMD_NM)
    missing = [k for k in need if k not in run.signals]
    if missing:
        raise RecordError(f"{mcap_file}: holds no {missing[0]} (not a whole afismc record)")
    names = list(run.joint_names)
    n = len(run.t_s)
    with atomic(out) as tmp, open(tmp, "wb") as fh:
        w = Writer(fh)
        state = w.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE)
        array = w.register_msgdef("std_msgs/msg/Float64MultiArray", FLOAT64_MULTI_ARRAY)
        layout = {"dim": [{"label": "joint", "size": len(names), "stride": len(names)}], "data_offset": 0}
        sig = {k: run.signals[k].tolist() for k in need}
        for k in range(n):
            t_ns = int(round(float(run.t_s[k]) * 1e9))
            header = {"stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}, "frame_id": "world"}
            w.write_message("/joint_states", state, {"header": header, "name": names, "position": sig[Q_RAD][k],
                                                     "velocity": sig[DQ_RAD_S][k], "effort": sig[TAU_APPLIED_NM][k]},
                            log_time=t_ns, sequence=k)
            w.write_message("/reference/joint_states", state,
                            {"header": header, "name": names, "position": sig[Q_DES_RAD][k],
                             "velocity": sig[DQ_DES_RAD_S][k], "effort": []}, log_time=t_ns, sequence=k)
            w.write_message("/control/tau_cmd", array, {"layout": layout, "data": sig[TAU_CMD_NM][k]},
                            log_time=t_ns, sequence=k)
        for name, data in run.metadata.items():
            if name.startswith("afismc.run"):
                w.add_metadata(name, data)
        if "plant.xml" in run.attachments:
            w.add_attachment(0, 0, "plant.xml", "application/xml", run.attachments["plant.xml"])
        w.finish()
    what = f"{mcap_file} ({n} steps" + ("" if run.complete else ", cut off") + ")"
    return out, what
