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

Chunks hold about ``chunk_s`` (1 s) of signal and the file is flushed after every block the
runner hands over, so a writer killed mid-run loses at most the open chunk.
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from ..config import to_dict
from . import pbwire
from .runinfo import provenance

#: a Message record's header in a chunk: opcode, record length, channel, sequence, two times
_RECORD_HEADER = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                           ("log_time", "<u8"), ("publish_time", "<u8")])      # 31 bytes, packed
_MESSAGE_RECORD_BYTES = _RECORD_HEADER.itemsize
_RECORD_LENGTH_OFFSET = 1 + 8                  # the record length counts what follows these


class _PackedMessageIndex(MessageIndex):
    """mcap's MessageIndex, written with one pack for all its (time, offset) pairs (same bytes)."""

    def write(self, stream) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        flat = [x for pair in self.records for x in pair]
        stream.write(struct.pack(f"<{len(flat)}Q", *flat))
        stream.finish_record()


class BlockWriter(Writer):
    """mcap's Writer with :meth:`add_message_rows`, a block of messages as one array.

    ``Writer.add_message`` costs about 8 us a message in Python (a record object, four struct
    packs, statistics); a run writes four a step.  :meth:`add_message_rows` does exactly what it
    does, record for record (same bytes, same message indexes, statistics and chunking; a test
    compares the files), with numpy.  It uses the Writer's private state, so it checks at
    construction that it is there and otherwise falls back to ``add_message``.
    """

    def __init__(self, output, chunk_size: int, compression: CompressionType):
        super().__init__(output, chunk_size=chunk_size, compression=compression)
        self._fast = all(hasattr(self, a) for a in ("_Writer__chunk_builder", "_Writer__statistics",
                                                    "_Writer__finalize_chunk", "_Writer__chunk_size"))

    def add_message_rows(self, channels, datas, log_times_ns, sequences) -> None:
        """Add G steps of one message per channel: step-major, channel-minor, as ``add_message``
        would in that order (publish time = log time).

        ``datas[c]`` is a (G, W_c) uint8 array, the payloads of channel ``channels[c]`` (a fixed
        width within the call); ``log_times_ns`` and ``sequences`` are (G,) and non-decreasing.
        """
        G, C = len(log_times_ns), len(channels)
        times = np.asarray(log_times_ns, dtype=np.uint64)
        if not self._fast or self._Writer__chunk_builder is None:
            for g in range(G):
                for c in range(C):
                    t = int(times[g])
                    self.add_message(int(channels[c]), t, datas[c][g].tobytes(), t, int(sequences[g]))
            return
        parts, rec_len = [], []
        H = _MESSAGE_RECORD_BYTES
        for c in range(C):
            h = np.empty(G, _RECORD_HEADER)
            h["op"], h["channel"] = int(Opcode.MESSAGE), channels[c]
            h["length"] = H - _RECORD_LENGTH_OFFSET + datas[c].shape[1]
            h["sequence"], h["log_time"], h["publish_time"] = sequences, times, times
            parts += [h.view(np.uint8).reshape(G, H), datas[c]]
            rec_len.append(H + datas[c].shape[1])
        flat = np.concatenate(parts, axis=1).reshape(-1)
        width = sum(rec_len)
        starts = (np.arange(G)[:, None] * width + np.cumsum([0] + rec_len[:-1])[None, :]).reshape(-1)
        ends = starts + np.tile(rec_len, G)
        chan = np.tile(np.asarray(channels, dtype=np.int64), G)
        t_msg = np.repeat(times, C)
        stats = self._Writer__statistics
        cb = self._Writer__chunk_builder
        limit = self._Writer__chunk_size
        M, pos = G * C, 0
        view = memoryview(flat)
        while pos < M:
            buf = cb.record_writer._buffer
            cur = buf.tell()
            base = int(starts[pos])
            # add_message finalizes right after the first message that takes the chunk past the limit
            j = int(np.searchsorted(ends[pos:] - base + cur, limit, side="right"))
            last = min(M, pos + j + 1)
            t0, t1 = int(t_msg[pos]), int(t_msg[last - 1])
            stats.message_start_time = t0 if stats.message_count == 0 else min(t0, stats.message_start_time)
            stats.message_end_time = max(t1, stats.message_end_time)
            stats.message_count += last - pos
            cb.message_start_time = t0 if cb.num_messages == 0 else min(t0, cb.message_start_time)
            cb.message_end_time = max(t1, cb.message_end_time)
            cb.num_messages += last - pos
            offsets = starts[pos:last] - base + cur
            first = pos % C          # channels in the order they first appear here (index order)
            for c in tuple(channels[first:]) + tuple(channels[:first]):
                sel = chan[pos:last] == c
                count = int(sel.sum())
                if not count:
                    continue
                stats.channel_message_counts[int(c)] += count
                index = cb.message_indices.get(int(c))
                if index is None:
                    index = cb.message_indices[int(c)] = _PackedMessageIndex(channel_id=int(c), records=[])
                index.records.extend(zip(t_msg[pos:last][sel].tolist(), offsets[sel].tolist()))
            buf.write(view[base:int(ends[last - 1])])
            if buf.tell() > limit:
                self._Writer__finalize_chunk()
            pos = last


REFERENCE_FIELDS = ("q_des_rad", "dq_des_rad_s", "ddq_des_rad_s2", "tip_des_m")
CONTROL_FIELDS = ("e_rad", "de_rad_s", "tau_cmd_nm", "tau_applied_nm", "disturbance_nm", "tip_m")


def _units(fields, controller: str) -> dict[str, str]:
    from ..experiment import SIGNAL_UNITS, controller_signal_units
    units = {**SIGNAL_UNITS, "e_rad": "rad", "de_rad_s": "rad/s", **controller_signal_units(controller)}
    return {f: units[f] for f in fields}


class McapSink:
    """Writes ``<out_dir>/<case>.mcap`` during a run (a :class:`afismc.experiment.Sink`).

    Args:
        path: the file to write.
        experiment_name / experiment_path / experiment_text: the experiment the case came from
            (its file is attached as it was read).
        chunk_s: seconds of signal per zstd chunk (the most a killed writer loses), s.
    """

    def __init__(self, path: Path, experiment_name: str = "", experiment_path: str = "",
                 experiment_text: str = "", chunk_s: float = 1.0):
        self.path = Path(path)
        self.experiment_name = experiment_name
        self.experiment_path = str(experiment_path)
        self.experiment_text = experiment_text
        self.chunk_s = float(chunk_s)
        self.write_s = 0.0          #: wall time spent in this sink, s
        self._writer = None

    # -- Sink protocol --------------------------------------------------------------------------
    def open(self, case, plant, signal_names, context) -> None:
        t0 = time.perf_counter()
        self.case = case
        n = plant.n_joints
        self.joint_names = list(plant.joint_names)
        self.body_names = list(plant.body_names)
        self.ctrl_fields = [s for s in signal_names if s.startswith("ctrl_")]
        self.control_fields = list(CONTROL_FIELDS) + self.ctrl_fields
        width = {"tip_des_m": 3, "tip_m": 3}
        ref_cls, ref_fd = pbwire.packed_double_message("afismc", "Reference", list(REFERENCE_FIELDS))
        ctl_cls, ctl_fd = pbwire.packed_double_message("afismc", "Control", self.control_fields)
        self._ref_layout = pbwire.Layout()
        for i, f in enumerate(REFERENCE_FIELDS):
            self._ref_layout.add_packed(i + 1, f, width.get(f, n))
        self._ctl_layout = pbwire.Layout()
        for i, f in enumerate(self.control_fields):
            self._ctl_layout.add_packed(i + 1, f, width.get(f, n))
        # JointStates.joints[j] = JointState{name=1, position=2, velocity=3, effort=5}
        self._js_layout = pbwire.Layout()
        for j, name in enumerate(self.joint_names):
            inner = (pbwire.Layout().add_const(pbwire.length_delimited(1, name.encode()))
                     .add_const(pbwire.tag(2, 1)).add_double("q_rad", j)
                     .add_const(pbwire.tag(3, 1)).add_double("dq_rad_s", j)
                     .add_const(pbwire.tag(5, 1)).add_double("tau_applied_nm", j))
            self._js_layout.add_layout(2, inner)
        # FrameTransform{timestamp=1, parent=2, child=3, translation=4, rotation=5}, without the
        # timestamp (its varint length changes with time; it is put in front per row)
        self._tf_layouts = []
        for b, name in enumerate(self.body_names):
            vec = pbwire.Layout()
            for c in range(3):
                vec.add_const(pbwire.tag(c + 1, 1)).add_double("body_pos_m", 3 * b + c)
            quat = pbwire.Layout()
            for c, src in enumerate((1, 2, 3, 0)):          # MuJoCo w,x,y,z -> x,y,z,w
                quat.add_const(pbwire.tag(c + 1, 1)).add_double("body_quat_wxyz", 4 * b + src)
            tf = (pbwire.Layout().add_const(pbwire.length_delimited(2, b"world"))
                  .add_const(pbwire.length_delimited(3, name.encode()))
                  .add_layout(4, vec).add_layout(5, quat))
            self._tf_layouts.append(tf)
        dt = plant.control_period_s
        self._dt_ns = int(round(dt * 1e9))
        # bytes per control step -> chunk size holding chunk_s of signal (derived, not configured)
        ts_len = len(pbwire.length_delimited(1, pbwire.timestamp(999_999_999)))
        per_step = (4 * _MESSAGE_RECORD_BYTES + self._ref_layout.size + self._ctl_layout.size
                    + ts_len + self._js_layout.size
                    + sum(2 + ts_len + tf.size for tf in self._tf_layouts))
        steps_per_chunk = max(1, int(round(self.chunk_s / dt)))
        self.chunk_size_bytes = per_step * steps_per_chunk
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        w = self._writer = BlockWriter(self._file, chunk_size=self.chunk_size_bytes,
                                  compression=CompressionType.ZSTD)
        prov = provenance()
        w.start(profile="", library=f"afismc {prov['afismc_version']}")
        ch_meta = {"joint_names": json.dumps(self.joint_names)}
        self._ch = {}
        for topic, cls, fd, fields in (
                ("/joint_states", JointStates, JointStates.DESCRIPTOR.file, None),
                ("/tf", FrameTransforms, FrameTransforms.DESCRIPTOR.file, None),
                ("/reference", ref_cls, ref_fd, REFERENCE_FIELDS),
                ("/control", ctl_cls, ctl_fd, self.control_fields)):
            sid = w.register_schema(cls.DESCRIPTOR.full_name, "protobuf", pbwire.file_descriptor_set(fd))
            meta = dict(ch_meta)
            if fields is not None:
                meta["units"] = json.dumps(_units(fields, case.controller))
            if topic == "/tf":
                meta["body_names"] = json.dumps(self.body_names)
            self._ch[topic] = w.register_channel(topic, "protobuf", sid, meta)
        run_meta = {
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
        }
        w.add_metadata("afismc.run", run_meta)
        w.add_metadata("afismc.status", {"status": "running"})
        now = time.time_ns()
        w.add_attachment(now, 0, "plant.xml", "application/xml", plant.mjcf().encode())
        if self.experiment_text:
            w.add_attachment(now, 0, Path(self.experiment_path).name or "experiment.toml",
                             "application/toml", self.experiment_text.encode())
        self._file.flush()
        self.write_s += time.perf_counter() - t0

    def write(self, k0: int, k1: int, t_s, signals) -> None:
        t0 = time.perf_counter()
        B = k1 - k0
        n = len(self.joint_names)
        blk = {k: v[k0:k1].reshape(B, -1) for k, v in signals.items()}
        blk["e_rad"] = blk["q_rad"] - blk["q_des_rad"]
        blk["de_rad_s"] = blk["dq_rad_s"] - blk["dq_des_rad_s"]
        js = self._js_layout.encode(blk, B)
        ref = self._ref_layout.encode(blk, B)
        ctl = self._ctl_layout.encode(blk, B)
        tfs = [tf.encode(blk, B) for tf in self._tf_layouts]
        assert blk["q_rad"].shape[1] == n
        w = self._writer
        c_js, c_tf, c_ref, c_ctl = (self._ch[t] for t in ("/joint_states", "/tf", "/reference", "/control"))
        t_ns = (k0 + np.arange(B, dtype=np.int64)) * self._dt_ns
        seq = k0 + np.arange(B, dtype=np.int64)
        channels = (c_js, c_tf, c_ref, c_ctl)
        for a, b, ts in pbwire.timestamp_field_runs(t_ns):
            G, W = b - a, ts.shape[1]
            tf_parts = []
            for tf in tfs:             # FrameTransforms.transforms[b] = {timestamp, parent, child, ...}
                prefix = np.frombuffer(pbwire.length_prefix(1, W + tf.shape[1]), dtype=np.uint8)
                tf_parts += [np.broadcast_to(prefix, (G, len(prefix))), ts, tf[a:b]]
            w.add_message_rows(channels, [np.concatenate([ts, js[a:b]], axis=1), np.concatenate(tf_parts, axis=1),
                                          ref[a:b], ctl[a:b]], t_ns[a:b], seq[a:b])
        self._file.flush()
        self.write_s += time.perf_counter() - t0

    def close(self, result) -> None:
        t0 = time.perf_counter()
        if self._writer is None:
            return
        status = {"status": "ok" if result.ok else "failed", "error": result.error or "",
                  "steps_completed": str(len(result.t_s)),
                  "metrics": json.dumps(result.metrics, default=float)}
        self._writer.add_metadata("afismc.status", status)
        self._writer.finish()
        self._file.close()
        self._writer = None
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


def read_mcap(path: str | Path, streaming: bool = False) -> McapRun:
    """Read a run's MCAP: indexed (needs a finished file) or streaming (recovers a cut-off file)."""
    from mcap.reader import NonSeekingReader, make_reader
    from mcap.records import Attachment, Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    schemas, channels = {}, {}
    rows: dict[str, list] = {}
    metadata: dict[str, dict[str, str]] = {}
    statuses: list[dict] = []
    attachments: dict[str, bytes] = {}
    complete = True
    with open(path, "rb") as f:
        if streaming:
            records = []
            try:
                for rec in StreamReader(f, skip_magic=False).records:
                    records.append(rec)
            except Exception:          # a cut-off tail: keep every record read before it
                complete = False
            for rec in records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    rows.setdefault(channels[rec.channel_id].topic, []).append(rec)
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
                    if rec.name == "afismc.status":
                        statuses.append(dict(rec.metadata))
                elif isinstance(rec, Attachment):
                    attachments[rec.name] = bytes(rec.data)
        else:
            reader = make_reader(f)
            if isinstance(reader, NonSeekingReader):
                raise ValueError(f"{path}: not a seekable MCAP")
            summary = reader.get_summary()
            if summary is None:
                raise ValueError(f"{path}: no summary (the writer did not finish); read it with streaming=True")
            for schema, channel, msg in reader.iter_messages(log_time_order=True):
                schemas[schema.id] = schema
                channels[channel.id] = channel
                rows.setdefault(channel.topic, []).append(msg)
            for m in reader.iter_metadata():
                metadata[m.name] = dict(m.metadata)
                if m.name == "afismc.status":
                    statuses.append(dict(m.metadata))
            for a in reader.iter_attachments():
                attachments[a.name] = bytes(a.data)
    by_topic = {c.topic: c for c in channels.values()}
    counts = {t: len(v) for t, v in rows.items()}
    n = min(counts.values()) if counts else 0        # steps with every channel present
    joint_names = json.loads(by_topic["/joint_states"].metadata["joint_names"]) if "/joint_states" in by_topic else []
    body_names = json.loads(by_topic["/tf"].metadata["body_names"]) if "/tf" in by_topic else []
    sig: dict[str, np.ndarray] = {}
    seq = np.array([m.sequence for m in rows.get("/joint_states", [])[:n]], dtype=np.int64)
    dt_s = float(metadata.get("afismc.run", {}).get("control_period_s", "nan"))

    def decode(topic):
        ch = by_topic[topic]
        cls = pbwire.message_class_from_schema(schemas[ch.schema_id].name, schemas[ch.schema_id].data)
        return [cls.FromString(m.data) for m in rows[topic][:n]]

    if n:
        js = decode("/joint_states")
        sig["q_rad"] = np.array([[j.position for j in m.joints] for m in js])
        sig["dq_rad_s"] = np.array([[j.velocity for j in m.joints] for m in js])
        sig["tau_applied_nm"] = np.array([[j.effort for j in m.joints] for m in js])
        tf = decode("/tf")
        sig["body_pos_m"] = np.array([[(x.translation.x, x.translation.y, x.translation.z)
                                       for x in m.transforms] for m in tf])
        sig["body_quat_wxyz"] = np.array([[(x.rotation.w, x.rotation.x, x.rotation.y, x.rotation.z)
                                           for x in m.transforms] for m in tf])
        for topic in ("/reference", "/control"):
            msgs = decode(topic)
            for fdesc in msgs[0].DESCRIPTOR.fields:
                sig[fdesc.name] = np.array([list(getattr(m, fdesc.name)) for m in msgs])
    return McapRun(path, seq * dt_s, sig, metadata, attachments, counts, joint_names, body_names,
                   complete, statuses)
