"""The record of a run: one MCAP file per case, written while the case runs.

Channels (one message per control step each; log_time = simulated time in ns from t = 0):

==================  =========================  ======================================================
topic               schema (protobuf)          content
==================  =========================  ======================================================
``/joint_states``   ``foxglove.JointStates``   per joint (MJCF joint name): position rad, velocity
                                               rad/s, effort = torque applied at the joint N m
``/tf``             ``foxglove.FrameTransforms`` world pose of every body (parent ``world``, child =
                                               MJCF body name), m and unit quaternion
``/reference``      ``afismc.Reference``       q_des_rad, dq_des_rad_s, ddq_des_rad_s2, tip_des_m
``/control``        ``afismc.Control``         e_rad, de_rad_s, tau_cmd_nm, tau_applied_nm,
                                               disturbance_nm, tip_m, and the controller's signals
                                               ``ctrl_<name>`` (s rad/s, tau_nominal / tau_switching
                                               N m, kp 1/s, ki 1/s^2)
==================  =========================  ======================================================

``afismc.*`` schemas are ``repeated double`` fields, one per signal, joints in MJCF order; each
channel's metadata gives the unit of every field.  Metadata records: ``afismc.run`` (the resolved
case config as JSON, seed, experiment, versions, git commit, platform) and ``afismc.status``
(written ``running`` at the start and ``ok`` / ``failed`` with the reason at the end; a file whose
last status is ``running`` was cut off).  Attachments: ``plant.xml`` (the compiled MJCF exactly as
it ran, variants applied) and the experiment file.

The file is written by foxglove-sdk's MCAP writer (no private state of any library is touched):
the messages' protobuf bytes are built a block at a time here (:mod:`afismc.logs.pbwire`,
:func:`encode_block`) and handed over one message at a time; the layout of the file is a pure
function of the run (:func:`mcap_layout`).  Chunks hold at most ``chunk_s`` (1 s) of signal, and
every block the runner hands over ends a chunk and is flushed, so a writer killed mid-run loses
only what it had not been handed yet.  Sequence numbers are foxglove's own (from 1); a step's
time is its ``log_time``.
"""

from __future__ import annotations

import json
import os
import struct
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from afismc.config import to_dict
from afismc.errors import OutputError, RecordError
from afismc.files import exclusive_temp
from afismc.logs import pbwire
from afismc.logs.runinfo import provenance
from afismc.signals import (
    BODY_POS_M,
    BODY_QUAT_WXYZ,
    DDQ_DES_RAD_S2,
    DE_RAD_S,
    DISTURBANCE_NM,
    DQ_DES_RAD_S,
    DQ_RAD_S,
    E_RAD,
    Q_DES_RAD,
    Q_RAD,
    TAU_APPLIED_NM,
    TAU_CMD_NM,
    TIP_DES_M,
    TIP_M,
    is_ctrl,
)

REFERENCE_FIELDS = (Q_DES_RAD, DQ_DES_RAD_S, DDQ_DES_RAD_S2, TIP_DES_M)
CONTROL_FIELDS = (E_RAD, DE_RAD_S, TAU_CMD_NM, TAU_APPLIED_NM, DISTURBANCE_NM, TIP_M)
TOPICS = ("/joint_states", "/tf", "/reference", "/control")
#: bytes a Message record adds to its payload in a chunk (opcode, length, channel, sequence, 2 times)
MESSAGE_RECORD_BYTES = 1 + 8 + 2 + 4 + 8 + 8


@dataclass(frozen=True)
class ChannelLayout:
    """One channel: its schema (protobuf FileDescriptorSet), metadata and fixed message layout."""
    topic: str
    schema_name: str
    schema_data: bytes
    metadata: dict[str, str]


@dataclass(frozen=True)
class McapLayout:
    """What a run's MCAP looks like, derived from the run alone (no file involved).

    ``reference``/``control``/``joint_states`` encode a block of steps (block arrays by signal
    name) into (G, W) payload bytes; ``transforms`` one layout per body (the timestamp, whose
    length varies, is put in front per row); ``chunk_size_bytes`` holds ``chunk_s`` of signal.
    """
    channels: tuple[ChannelLayout, ...]
    reference: pbwire.Layout
    control: pbwire.Layout
    joint_states: pbwire.Layout
    transforms: tuple[pbwire.Layout, ...]
    dt_ns: int
    chunk_size_bytes: int


def mcap_layout(joint_names, body_names, signal_names, units: dict[str, str], control_period_s: float,
                chunk_s: float = 1.0) -> McapLayout:
    """The channels, schemas and message layouts of a run's MCAP (see the module docstring)."""
    n = len(joint_names)
    control_fields = list(CONTROL_FIELDS) + [s for s in signal_names if is_ctrl(s)]
    width = {TIP_DES_M: 3, TIP_M: 3}
    ref_cls, ref_fd = pbwire.packed_double_message("afismc", "Reference", list(REFERENCE_FIELDS))
    ctl_cls, ctl_fd = pbwire.packed_double_message("afismc", "Control", control_fields)
    ref = pbwire.Layout()
    for i, f in enumerate(REFERENCE_FIELDS):
        ref.add_packed(i + 1, f, width.get(f, n))
    ctl = pbwire.Layout()
    for i, f in enumerate(control_fields):
        ctl.add_packed(i + 1, f, width.get(f, n))
    # JointStates.joints[j] = JointState{name=1, position=2, velocity=3, effort=5}
    js = pbwire.Layout()
    for j, name in enumerate(joint_names):
        js.add_layout(2, pbwire.Layout().add_const(pbwire.length_delimited(1, name.encode()))
                      .add_const(pbwire.tag(2, 1)).add_double(Q_RAD, j)
                      .add_const(pbwire.tag(3, 1)).add_double(DQ_RAD_S, j)
                      .add_const(pbwire.tag(5, 1)).add_double(TAU_APPLIED_NM, j))
    # FrameTransform{timestamp=1, parent=2, child=3, translation=4, rotation=5}, without the timestamp
    tfs = []
    for b, name in enumerate(body_names):
        vec, quat = pbwire.Layout(), pbwire.Layout()
        for c in range(3):
            vec.add_const(pbwire.tag(c + 1, 1)).add_double(BODY_POS_M, 3 * b + c)
        for c, src in enumerate((1, 2, 3, 0)):          # MuJoCo w,x,y,z -> x,y,z,w
            quat.add_const(pbwire.tag(c + 1, 1)).add_double(BODY_QUAT_WXYZ, 4 * b + src)
        tfs.append(pbwire.Layout().add_const(pbwire.length_delimited(2, b"world"))
                   .add_const(pbwire.length_delimited(3, name.encode())).add_layout(4, vec).add_layout(5, quat))
    joint_meta = {"joint_names": json.dumps(list(joint_names))}
    channels = (
        ChannelLayout("/joint_states", JointStates.DESCRIPTOR.full_name,
                      pbwire.file_descriptor_set(JointStates.DESCRIPTOR.file), joint_meta),
        ChannelLayout("/tf", FrameTransforms.DESCRIPTOR.full_name,
                      pbwire.file_descriptor_set(FrameTransforms.DESCRIPTOR.file),
                      joint_meta | {"body_names": json.dumps(list(body_names))}),
        ChannelLayout("/reference", ref_cls.DESCRIPTOR.full_name, pbwire.file_descriptor_set(ref_fd),
                      joint_meta | {"units": json.dumps({f: units[f] for f in REFERENCE_FIELDS})}),
        ChannelLayout("/control", ctl_cls.DESCRIPTOR.full_name, pbwire.file_descriptor_set(ctl_fd),
                      joint_meta | {"units": json.dumps({f: units[f] for f in control_fields})}))
    # bytes per control step -> the chunk size that holds chunk_s of signal (derived, not configured)
    ts_len = len(pbwire.length_delimited(1, pbwire.timestamp(999_999_999)))
    per_step = (4 * MESSAGE_RECORD_BYTES + ref.size + ctl.size + ts_len + js.size
                + sum(2 + ts_len + tf.size for tf in tfs))
    return McapLayout(channels, ref, ctl, js, tuple(tfs), int(round(control_period_s * 1e9)),
                      per_step * max(1, int(round(chunk_s / control_period_s))))


def encode_block(layout: McapLayout, k0: int, k1: int, signals: dict[str, np.ndarray]):
    """Steps k0..k1 as messages: yields (log_time_ns (G,), {topic: (G, W) payload bytes}) per run of
    steps whose timestamps encode to the same length."""
    B = k1 - k0
    blk = {k: v[k0:k1].reshape(B, -1) for k, v in signals.items()}
    blk[E_RAD] = blk[Q_RAD] - blk[Q_DES_RAD]
    blk[DE_RAD_S] = blk[DQ_RAD_S] - blk[DQ_DES_RAD_S]
    js = layout.joint_states.encode(blk, B)
    ref = layout.reference.encode(blk, B)
    ctl = layout.control.encode(blk, B)
    tfs = [tf.encode(blk, B) for tf in layout.transforms]
    t_ns = (k0 + np.arange(B, dtype=np.int64)) * layout.dt_ns
    for a, b, ts in pbwire.timestamp_field_runs(t_ns):
        G, W = b - a, ts.shape[1]
        tf_parts = []
        for tf in tfs:             # FrameTransforms.transforms[b] = {timestamp, parent, child, ...}
            prefix = np.frombuffer(pbwire.length_prefix(1, W + tf.shape[1]), dtype=np.uint8)
            tf_parts += [np.broadcast_to(prefix, (G, len(prefix))), ts, tf[a:b]]
        yield t_ns[a:b], {"/joint_states": np.concatenate([ts, js[a:b]], axis=1),
                          "/tf": np.concatenate(tf_parts, axis=1), "/reference": ref[a:b], "/control": ctl[a:b]}


class McapSink:
    """Writes ``<out_dir>/<case>.mcap`` during a run (an :class:`afismc.sim.sinks.Sink`), through
    foxglove-sdk's MCAP writer.

    Args:
        path: the file to write.
        experiment_name / experiment_path / experiment_text: the experiment the case came from
            (its file is attached as it was read).
        chunk_s: seconds of signal per zstd chunk at most, s (every block the run hands over also
            ends a chunk and is flushed, so a killed writer loses at most what it had not yet
            been handed).
    """

    def __init__(self, path: Path, experiment_name: str = "", experiment_path: str | Path = "",
                 experiment_text: str = "", chunk_s: float = 1.0):
        self.path = Path(path)
        self.experiment_name = experiment_name
        self.experiment_path = str(experiment_path)
        self.experiment_text = experiment_text
        self.chunk_s = float(chunk_s)
        self.write_s = 0.0          #: wall time spent in this sink, s
        self._writer: Any = None                 # foxglove's MCAPWriter while open

    def open(self, case, plant, signal_names, context) -> None:
        t0 = time.perf_counter()
        self.layout = mcap_layout(plant.joint_names, plant.body_names, signal_names, context["units"],
                                  plant.control_period_s, self.chunk_s)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._context = foxglove.Context()
        options = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=self.layout.chunk_size_bytes,
                                   profile="")
        #: written here while the run runs; renamed to ``path`` once the file is finished
        self.partial_path = exclusive_temp(self.path)      # unique, never a planted link
        try:
            self._writer = foxglove.open_mcap(self.partial_path, allow_overwrite=True, context=self._context,
                                              writer_options=options)
        except Exception as exc:
            raise OutputError(f"{self.path}: cannot open it for writing: {exc}") from exc
        self._channels = {c.topic: foxglove.Channel(c.topic, message_encoding="protobuf", metadata=c.metadata,
                                                    schema=foxglove.Schema(name=c.schema_name, encoding="protobuf",
                                                                           data=c.schema_data),
                                                    context=self._context)
                          for c in self.layout.channels}
        prov = provenance()
        self._writer.write_metadata("afismc.run", {
            "experiment": self.experiment_name,
            "experiment_file": self.experiment_path,
            "case": case.name,
            "controller": case.controller,
            "belief": case.belief,
            "seed": str(case.seed),
            "config": json.dumps(to_dict(case), sort_keys=True),
            "plant": json.dumps(context.get("plant", {}), sort_keys=True),
            "n_steps": str(context.get("n_steps", case.n_steps)),
            "control_period_s": repr(plant.control_period_s),
            **prov,
        })
        self._writer.write_metadata("afismc.status", {"status": "running"})
        now = time.time_ns()
        self._writer.attach(log_time=now, create_time=now, name="plant.xml", media_type="application/xml",
                            data=plant.mjcf().encode())
        if self.experiment_text:
            self._writer.attach(log_time=now, create_time=now,
                                name=Path(self.experiment_path).name or "experiment.toml",
                                media_type="application/toml", data=self.experiment_text.encode())
        self._writer.flush()
        self.write_s += time.perf_counter() - t0

    def write(self, k0: int, k1: int, t_s, signals) -> None:
        t0 = time.perf_counter()
        channels = [(self._channels[t], t) for t in TOPICS]
        try:
            for t_ns, payloads in encode_block(self.layout, k0, k1, signals):
                rows = {t: [r.tobytes() for r in payloads[t]] for t in TOPICS}
                for g, t in enumerate(t_ns.tolist()):
                    for ch, topic in channels:
                        ch.log(rows[topic][g], log_time=t)
            self._writer.flush()        # ends the chunk: everything handed over survives a kill
        except Exception as exc:        # the writer's disk is full, or its file too large
            raise OutputError(f"{self.path}: cannot write it: {exc}") from exc
        self.write_s += time.perf_counter() - t0

    def close(self, result) -> None:
        """Mark the file ``ok`` or ``failed`` (with the reason and the steps completed), finish
        it, and rename it into place; a file that cannot be finished stays ``.partial``."""
        t0 = time.perf_counter()
        if self._writer is None:
            return
        status = {"status": "ok" if result.ok else "failed", "error": result.error or "",
                  "steps_completed": str(len(result.t_s)),
                  "metrics": json.dumps(result.metrics, default=float)}
        writer, self._writer = self._writer, None
        try:
            writer.write_metadata("afismc.status", status)
            for ch in self._channels.values():
                ch.close()
            writer.close()
            os.replace(self.partial_path, self.path)
        except Exception as exc:
            raise OutputError(f"{self.path}: cannot finish it ({exc}); what was written is in "
                              f"{self.partial_path}") from exc
        result.files["mcap"] = str(self.path)
        self.write_s += time.perf_counter() - t0


# -- reading back ----------------------------------------------------------------------------------
@dataclass
class McapRun:
    """A run read back from its MCAP: signals as (n_steps, ...) arrays, like RunResult.signals."""
    path: Path
    t_s: np.ndarray
    signals: dict[str, np.ndarray]
    metadata: dict[str, dict[str, str]]           # last record of each name
    attachments: dict[str, bytes]
    message_counts: dict[str, int]
    joint_names: list[str]
    body_names: list[str]
    complete: bool                                 # False: read by streaming past a cut-off end
    statuses: list[dict] = field(default_factory=list)

    @property
    def status(self) -> str:
        return self.statuses[-1]["status"] if self.statuses else "unknown"

    @property
    def config(self) -> dict:
        return json.loads(self.metadata["afismc.run"]["config"])


MAGIC = b"\x89MCAP0\r\n"


def verify(path: Path) -> str:
    """"complete" if ``path`` is a finished MCAP whose data and summary CRCs hold, "cut off" if it
    starts as an MCAP but was never finished; anything else raises :class:`RecordError`.

    The chunk CRCs are checked by the readers (``validate_crcs``); these two CRCs cover every other
    byte of a finished file (MCAP's data section CRC is over the file from its magic to the
    DataEnd record, the summary CRC over the summary up to the footer's CRC field).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordError(f"{path}: cannot read it: {exc.strerror}") from None
    if not data:
        raise RecordError(f"{path}: empty file, not a run record")
    if not data.startswith(MAGIC):
        raise RecordError(f"{path}: not an MCAP file (no MCAP magic at its start)")
    footer_len = 1 + 8 + 20
    if not data.endswith(MAGIC) or len(data) < 2 * len(MAGIC) + footer_len + 13:
        return "cut off"
    footer = len(data) - len(MAGIC) - footer_len
    if data[footer] != 0x02:
        return "cut off"
    summary_start, _, summary_crc = struct.unpack("<QQI", data[footer + 9:footer + footer_len])
    if summary_start and summary_crc and zlib.crc32(data[summary_start:footer + 9 + 16]) != summary_crc:
        raise RecordError(f"{path}: corrupt: the summary section's CRC does not match")
    data_end = (summary_start or footer) - 13
    if data_end < len(MAGIC) or data[data_end] != 0x0F:
        raise RecordError(f"{path}: corrupt: no DataEnd record where the footer says the data ends")
    (data_crc,) = struct.unpack("<I", data[data_end + 9:data_end + 13])
    if data_crc and zlib.crc32(data[:data_end]) != data_crc:
        raise RecordError(f"{path}: corrupt: the data section's CRC does not match (a changed byte)")
    return "complete"


@dataclass
class _Records:
    """What a read collected, by kind (one pass over the file)."""
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    rows: dict = field(default_factory=dict)              # topic -> [Message]
    metadata: dict = field(default_factory=dict)          # name -> last record's dict
    statuses: list = field(default_factory=list)          # every afismc.status, in order
    attachments: dict = field(default_factory=dict)
    complete: bool = True

    def add_metadata(self, name: str, values) -> None:
        self.metadata[name] = dict(values)
        if name == "afismc.status":
            self.statuses.append(dict(values))


def _stream(f, path: Path) -> _Records:
    out = _Records()
    records = []
    try:
        for rec in StreamReader(f, skip_magic=False, validate_crcs=True).records:
            records.append(rec)
    except Exception:          # a cut-off (or corrupt) tail: keep every record read before it
        out.complete = False
    for rec in records:
        if isinstance(rec, Schema):
            out.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            out.channels[rec.id] = rec
        elif isinstance(rec, Message):
            out.rows.setdefault(out.channels[rec.channel_id].topic, []).append(rec)
        elif isinstance(rec, Metadata):
            out.add_metadata(rec.name, rec.metadata)
        elif isinstance(rec, Attachment):
            out.attachments[rec.name] = bytes(rec.data)
    return out


def _indexed(f, path: Path) -> _Records:
    out = _Records()
    reader = make_reader(f, validate_crcs=True)
    if isinstance(reader, NonSeekingReader):
        raise ValueError(f"{path}: not a seekable MCAP")
    if reader.get_summary() is None:
        raise ValueError(f"{path}: no summary (the writer did not finish); read it with streaming=True")
    for schema, channel, msg in reader.iter_messages(log_time_order=True):
        if schema is None:
            raise ValueError(f"{path}: channel {channel.topic!r} has no schema (not an afismc record)")
        out.schemas[schema.id] = schema
        out.channels[channel.id] = channel
        out.rows.setdefault(channel.topic, []).append(msg)
    for m in reader.iter_metadata():
        out.add_metadata(m.name, m.metadata)
    for a in reader.iter_attachments():
        out.attachments[a.name] = bytes(a.data)
    return out


def read_mcap(path: str | Path, streaming: bool = False) -> McapRun:
    """Read a run's MCAP, every CRC checked (:func:`verify`): indexed (a finished file) or streaming
    (also a cut-off file: every whole chunk before the cut).  A file that is empty, not an MCAP,
    corrupt or not an afismc run record raises :class:`RecordError`."""
    path = Path(path)
    integrity = verify(path)
    if integrity == "cut off" and not streaming:
        raise RecordError(f"{path}: cut off (the writer did not finish it); read it with streaming=True")
    try:
        with open(path, "rb") as f:
            r = _stream(f, path) if streaming else _indexed(f, path)
    except RecordError:
        raise
    except Exception as exc:
        raise RecordError(f"{path}: corrupt: {type(exc).__name__}: {exc}") from None
    if "afismc.run" not in r.metadata or "/joint_states" not in {c.topic for c in r.channels.values()}:
        raise RecordError(f"{path}: an MCAP, but not an afismc run record (no afismc.run metadata or channels)")
    by_topic = {c.topic: c for c in r.channels.values()}
    counts = {t: len(v) for t, v in r.rows.items()}
    n = min(counts.values()) if counts else 0        # steps with every channel present
    joint_names = json.loads(by_topic["/joint_states"].metadata["joint_names"]) if "/joint_states" in by_topic else []
    body_names = json.loads(by_topic["/tf"].metadata["body_names"]) if "/tf" in by_topic else []
    dt_s = float(r.metadata.get("afismc.run", {}).get("control_period_s", "nan"))
    dt_ns = int(round(dt_s * 1e9)) if np.isfinite(dt_s) else 1
    # the tick of each step from its log time (foxglove numbers sequences itself, from 1)
    ticks = np.array([m.log_time for m in r.rows.get("/joint_states", [])[:n]], dtype=np.int64) // dt_ns
    sig = _signals(r, by_topic, n) if n else {}
    return McapRun(path, ticks * dt_s, sig, r.metadata, r.attachments, counts, joint_names, body_names,
                   r.complete, r.statuses)


def _signals(r: _Records, by_topic: dict, n: int) -> dict[str, np.ndarray]:
    """The first n steps of every channel decoded back to the run's signal arrays."""
    def decode(topic):
        ch = by_topic[topic]
        cls = pbwire.message_class_from_schema(r.schemas[ch.schema_id].name, r.schemas[ch.schema_id].data)
        return [cls.FromString(m.data) for m in r.rows[topic][:n]]

    sig: dict[str, np.ndarray] = {}
    js = decode("/joint_states")
    sig[Q_RAD] = np.array([[j.position for j in m.joints] for m in js])
    sig[DQ_RAD_S] = np.array([[j.velocity for j in m.joints] for m in js])
    sig[TAU_APPLIED_NM] = np.array([[j.effort for j in m.joints] for m in js])
    tf = decode("/tf")
    sig[BODY_POS_M] = np.array([[(x.translation.x, x.translation.y, x.translation.z)
                                   for x in m.transforms] for m in tf])
    sig[BODY_QUAT_WXYZ] = np.array([[(x.rotation.w, x.rotation.x, x.rotation.y, x.rotation.z)
                                       for x in m.transforms] for m in tf])
    for topic in ("/reference", "/control"):
        msgs = decode(topic)
        for fdesc in msgs[0].DESCRIPTOR.fields:
            sig[fdesc.name] = np.array([list(getattr(m, fdesc.name)) for m in msgs])
    return sig
