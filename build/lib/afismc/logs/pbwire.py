"""Protobuf wire encoding of fixed-layout messages, a whole block of control steps at once.

protobuf's Python runtime builds one message object per step (several microseconds each); the
messages of a run have a fixed layout (same fields, same lengths), so a block of them is built here
as one ``(B, L)`` byte array from numpy columns.  Only what the project's channels need is encoded:
doubles (wire type 1), packed repeated doubles, strings, and sub-messages.  The tests parse the
result with protobuf's own runtime (the schemas are protobuf descriptors), so the encoding is checked
against the reference implementation, not against itself.
"""

from __future__ import annotations

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import FileDescriptor


def varint(value: int) -> bytes:
    """Base-128 varint of a non-negative integer."""
    if value < 0:
        raise ValueError("varint of a negative number")
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def tag(field_number: int, wire_type: int) -> bytes:
    return varint((field_number << 3) | wire_type)


def length_delimited(field_number: int, payload: bytes) -> bytes:
    return length_prefix(field_number, len(payload)) + payload


def length_prefix(field_number: int, length: int) -> bytes:
    """Tag and length of a length-delimited field of ``length`` bytes."""
    return tag(field_number, 2) + varint(length)


def timestamp(t_ns: int) -> bytes:
    """google.protobuf.Timestamp{seconds, nanos} for ``t_ns`` ns (zero fields left out, as proto3 does)."""
    s, ns = divmod(int(t_ns), 1_000_000_000)
    return (tag(1, 0) + varint(s) if s else b"") + (tag(2, 0) + varint(ns) if ns else b"")


def varint_columns(values: np.ndarray, n_bytes: int) -> np.ndarray:
    """Varints of ``values`` (all of encoded length ``n_bytes``) as a (len(values), n_bytes) array."""
    v = np.asarray(values, dtype=np.uint64)
    out = np.empty((len(v), n_bytes), dtype=np.uint8)
    for j in range(n_bytes):
        byte = (v >> np.uint64(7 * j)) & np.uint64(0x7F)
        if j < n_bytes - 1:
            byte |= np.uint64(0x80)
        out[:, j] = byte
    return out


def varint_lengths(values: np.ndarray) -> np.ndarray:
    """Encoded length of the varint of each value (1 for 0)."""
    v = np.asarray(values, dtype=np.uint64)
    n = np.ones(len(v), dtype=np.int64)
    for j in range(1, 10):
        n += v >= np.uint64(1 << (7 * j))
    return n


def timestamp_field_runs(t_ns: np.ndarray):
    """The field ``1: google.protobuf.Timestamp`` of each time (ns), in runs of equal length.

    Yields (start, stop, bytes (stop - start, width)): each run holds consecutive rows whose
    encoding has the same layout (the varint lengths of seconds and nanos change rarely), so the
    messages of a run are fixed-layout and can be built as one array.  Byte for byte
    ``length_delimited(1, timestamp(t))``.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    s, ns = np.divmod(t, 1_000_000_000)
    ls = np.where(s > 0, varint_lengths(s), 0)
    lns = np.where(ns > 0, varint_lengths(ns), 0)
    key = ls * 16 + lns
    cuts = np.flatnonzero(np.diff(key)) + 1
    bounds = np.concatenate([[0], cuts, [len(t)]])
    for a, b in zip(bounds[:-1], bounds[1:]):
        if a == b:
            continue
        n_s, n_ns = int(ls[a]), int(lns[a])
        inner = (1 + n_s if n_s else 0) + (1 + n_ns if n_ns else 0)
        cols = [np.broadcast_to(np.array([0x0A, inner], dtype=np.uint8), (b - a, 2))]
        if n_s:
            cols += [np.full((b - a, 1), 0x08, dtype=np.uint8), varint_columns(s[a:b], n_s)]
        if n_ns:
            cols += [np.full((b - a, 1), 0x10, dtype=np.uint8), varint_columns(ns[a:b], n_ns)]
        yield int(a), int(b), np.concatenate(cols, axis=1)


class Layout:
    """A fixed message layout: constant bytes and 8-byte little-endian double slots, in order.

    ``add_const(b)`` appends constant bytes; ``add_double(key, col)`` appends one double taken from
    column ``col`` of block array ``key`` (shape (B, width)).  ``encode(block)`` gives (B, L) uint8.
    """

    def __init__(self):
        self._items: list[tuple] = []
        self.size = 0

    def add_const(self, data: bytes) -> "Layout":
        self._items.append(("c", np.frombuffer(data, dtype=np.uint8)))
        self.size += len(data)
        return self

    def add_double(self, key: str, col: int) -> "Layout":
        self._items.append(("d", key, col))
        self.size += 8
        return self

    def add_packed(self, field_number: int, key: str, width: int) -> "Layout":
        """A packed ``repeated double`` field holding columns 0..width-1 of ``key``."""
        self.add_const(tag(field_number, 2) + varint(8 * width))
        for c in range(width):
            self.add_double(key, c)
        return self

    def add_layout(self, field_number: int, inner: "Layout") -> "Layout":
        """A sub-message field with a fixed inner layout."""
        self.add_const(tag(field_number, 2) + varint(inner.size))
        self._items.extend(inner._items)
        self.size += inner.size
        return self

    def encode(self, block: dict[str, np.ndarray], n_rows: int) -> np.ndarray:
        out = np.empty((n_rows, self.size), dtype=np.uint8)
        pos = 0
        for item in self._items:
            if item[0] == "c":
                w = len(item[1])
                out[:, pos:pos + w] = item[1]
            else:
                w = 8
                col = np.ascontiguousarray(block[item[1]][:n_rows, item[2]], dtype="<f8")
                out[:, pos:pos + 8] = col.view(np.uint8).reshape(n_rows, 8)
            pos += w
        return out


# -- schemas ---------------------------------------------------------------------------------------
def file_descriptor_set(file: FileDescriptor) -> bytes:
    """Serialized FileDescriptorSet of ``file`` and everything it imports (MCAP's protobuf schema)."""
    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(f: FileDescriptor) -> None:
        if f.name in seen:
            return
        seen.add(f.name)
        for dep in f.dependencies:
            add(dep)
        proto = descriptor_pb2.FileDescriptorProto()
        f.CopyToProto(proto)
        fds.file.append(proto)

    add(file)
    return fds.SerializeToString()


def packed_double_message(package: str, name: str, fields: list[str]):
    """A protobuf message class with ``repeated double <field> = i + 1`` for each field name.

    Built in a private descriptor pool, so two runs with different controller signals never clash.
    """
    fp = descriptor_pb2.FileDescriptorProto(name=f"{package}/{name}.proto", package=package,
                                            syntax="proto3")
    msg = fp.message_type.add(name=name)
    for i, f in enumerate(fields):
        msg.field.add(name=f, number=i + 1, type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
                      label=descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED)
    pool = descriptor_pool.DescriptorPool()
    fd = pool.Add(fp)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{package}.{name}")), fd


def message_class_from_schema(schema_name: str, schema_data: bytes):
    """The protobuf message class named ``schema_name`` in a serialized FileDescriptorSet."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
