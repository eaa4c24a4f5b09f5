"""ROS1 bags (format 2.0), parsed here so that the index and records are read with numpy.

Index records are read with ``np.frombuffer``, each chunk is decompressed once (none, bz2
or lz4), chunks without a wanted topic are skipped, and message records are located with
vectorized offset arithmetic; chunks may come in any order. Uncompressed chunks are read in
place from a memory map of the file (no copy into a buffer, none to join chunks).
"""

from __future__ import annotations

import bz2
import mmap
import os
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import numpy as np

from helmetposer_data.bag.base import Bag, TopicInfo
from helmetposer_data.bag.fields import NS_PER_S
from helmetposer_data.bag.msgdef import Batch, gather, u32_at
from helmetposer_data.bag.records import BagError

if TYPE_CHECKING:
    from rosbags.interfaces import MessageDefinition

__all__ = ["ROS1_MAGIC", "Ros1Bag"]

#: First bytes of every ROS1 bag of format 2.0.
ROS1_MAGIC = b"#ROSBAG V2.0\n"

_BATCH_BYTES = 32 << 20  # decompressed chunk bytes decoded together

# ROS1 record op codes (bag format 2.0).
_OP_MSG_DATA = 0x02
_OP_BAG_HEADER = 0x03
_OP_INDEX_DATA = 0x04
_OP_CHUNK = 0x05
_OP_CHUNK_INFO = 0x06
_OP_CONNECTION = 0x07

_INDEX_ENTRY = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])

#: ``len("op=\x02")`` as a header field length, then the field: how a message record's op
#: field looks on the wire.
_MSG_OP_FIELD = np.frombuffer(struct.pack("<I", 4) + b"op=" + bytes([_OP_MSG_DATA]), np.uint8)


@dataclass(frozen=True)
class _Ros1Connection:
    id: int
    topic: str
    msgtype: str
    msgdef: MessageDefinition
    rank: int


@dataclass(frozen=True)
class _Ros1ChunkInfo:
    pos: int
    counts: dict[int, int]


@dataclass(frozen=True)
class _RawChunk:
    """A chunk record as read from the file, before decompression."""

    info: _Ros1ChunkInfo
    raw: bytes
    compression: str
    size: int
    what: str
    entries: dict[int, np.ndarray]
    data_at: int = -1  # where the data lies in the file's map (uncompressed, mapped), else -1
    stored: int = 0  # its length there


def _normalize_msgtype(name: str) -> str:
    """``sensor_msgs/Imu`` -> ``sensor_msgs/msg/Imu`` (ROS2 style, like rosbags)."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def _normalize_topic(name: str) -> str:
    """Collapse repeated slashes, keep a leading one (as rosbags does)."""
    return ("/" if name.startswith("/") else "") + "/".join(x for x in name.split("/") if x)


class Ros1Bag(Bag):
    """A ROS1 bag (format 2.0): plain, bz2 or lz4 chunks, in any order."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.file: BinaryIO = path.open("rb")
        self.size = path.stat().st_size
        self._map: np.ndarray | None = None
        self._map_tried = False
        try:
            self.connections, self.chunk_infos = self._read_index()
        except BaseException:
            self.file.close()
            raise
        counts: dict[int, int] = {}
        for info in self.chunk_infos:
            for conn_id, count in info.counts.items():
                counts[conn_id] = counts.get(conn_id, 0) + count
        grouped: dict[str, list[_Ros1Connection]] = {}
        for conn in self.connections.values():
            grouped.setdefault(conn.topic, []).append(conn)
        self._topic_connections = grouped
        self.topics = {
            topic: TopicInfo(
                tuple(sorted({c.msgtype for c in conns})),
                tuple(conns),
                sum(counts.get(c.id, 0) for c in conns),
            )
            for topic, conns in grouped.items()
        }

    def close(self) -> None:
        """Close the file (a memory map lives on while decoded arrays still use it)."""
        self._map = None
        self.file.close()

    def _whole(self) -> np.ndarray | None:
        """The file as a read-only uint8 array over a memory map (None: it cannot be mapped)."""
        if not self._map_tried:
            self._map_tried = True
            try:
                mapped = mmap.mmap(self.file.fileno(), 0, access=mmap.ACCESS_READ)
            except (OSError, ValueError):  # an empty file, a file system without mmap
                return None
            self._map = np.frombuffer(mapped, dtype=np.uint8)
        return self._map

    # ---- low-level records -------------------------------------------------------------

    def _truncated(self, what: str) -> BagError:
        return BagError(
            f"{self.path}: the file ends inside {what} ({self.size} bytes): it is truncated "
            "(an interrupted copy or download: fetch it again) or its recording was cut off "
            f"(repair with `rosbag reindex {self.path}`)"
        )

    def _read_exact(self, n: int, what: str) -> bytes:
        data = self.file.read(n)
        if len(data) != n:
            raise self._truncated(what)
        return data

    def _read_u32(self, what: str) -> int:
        return int(struct.unpack("<I", self._read_exact(4, what))[0])

    def _read_header(self, what: str) -> dict[str, bytes]:
        header_len = self._read_u32(what)
        if header_len > self.size:
            raise self._corrupt(what, f"header length {header_len}")
        return self._parse_header(self._read_exact(header_len, what), what)

    def _corrupt(self, what: str, detail: str) -> BagError:
        return BagError(
            f"{self.path}: {what} is damaged ({detail}); the file is corrupt: fetch it again, "
            f"or try `rosbag reindex {self.path}`"
        )

    def _parse_header(self, raw: bytes, what: str) -> dict[str, bytes]:
        fields: dict[str, bytes] = {}
        i = 0
        while i < len(raw):
            if i + 4 > len(raw):
                raise self._corrupt(what, "a record header field is cut")
            (n,) = struct.unpack_from("<I", raw, i)
            item = raw[i + 4 : i + 4 + n]
            name, sep, value = item.partition(b"=")
            if len(item) != n or not sep:
                raise self._corrupt(what, "a record header field is malformed")
            fields[name.decode("ascii", "replace")] = value
            i += 4 + n
        return fields

    def _field(self, header: dict[str, bytes], name: str, fmt: str, what: str) -> int:
        """An integer header field (``fmt`` is its struct format)."""
        value = header.get(name)
        if value is None or len(value) != struct.calcsize(fmt):
            raise self._corrupt(what, f"field {name!r} missing or malformed")
        return int(struct.unpack(fmt, value)[0])

    def _expect_op(self, header: dict[str, bytes], op: int, what: str) -> None:
        have = header.get("op")
        if have != bytes([op]):
            raise self._corrupt(what, f"expected record op {op:#04x}, found {have!r}")

    # ---- bag header and index ----------------------------------------------------------

    def _read_index(self) -> tuple[dict[int, _Ros1Connection], list[_Ros1ChunkInfo]]:
        if self.size == 0:
            raise BagError(f"{self.path}: the file is empty (0 bytes); it is not a bag")
        magic = self.file.read(len(ROS1_MAGIC))
        if magic != ROS1_MAGIC:
            if magic.startswith(b"#ROSBAG V"):
                version = magic.decode("ascii", "replace").strip()
                raise BagError(
                    f"{self.path}: {version!r} bags are not supported; only ROS bag format "
                    "2.0 (ROS1 since 2010) is. Migrate it with `rosbag reindex` on ROS1."
                )
            raise BagError(
                f"{self.path}: not a ROS1 bag (it starts with {magic[:16]!r}, expected "
                f"{ROS1_MAGIC!r}); for ROS2 pass the bag directory or its .db3/.mcap file"
            )
        what = "the bag header"
        header = self._read_header(what)
        self._expect_op(header, _OP_BAG_HEADER, what)
        index_pos = self._field(header, "index_pos", "<Q", what)
        conn_count = self._field(header, "conn_count", "<I", what)
        chunk_count = self._field(header, "chunk_count", "<I", what)
        if header.get("encryptor"):
            raise BagError(f"{self.path}: encrypted bags are not supported")
        if index_pos == 0:
            raise BagError(
                f"{self.path}: the bag is not indexed (its recording was interrupted before "
                f"the index was written). Repair it with `rosbag reindex {self.path}`."
            )
        if index_pos >= self.size:
            raise self._truncated("the index")
        self.file.seek(index_pos)
        connections: dict[int, _Ros1Connection] = {}
        for rank in range(conn_count):
            conn = self._read_connection(rank)
            connections[conn.id] = conn
        chunk_infos = [self._read_chunk_info() for _ in range(chunk_count)]
        return connections, chunk_infos

    def _read_connection(self, rank: int) -> _Ros1Connection:
        from rosbags.interfaces import MessageDefinition, MessageDefinitionFormat

        what = "a connection record"
        header = self._read_header(what)
        self._expect_op(header, _OP_CONNECTION, what)
        conn_id = self._field(header, "conn", "<I", what)
        topic = header.get("topic", b"").decode("utf-8", "replace")
        data_len = self._read_u32(what)
        fields = self._parse_header(self._read_exact(data_len, what), what)
        msgtype = fields.get("type", b"").decode("utf-8", "replace")
        msgdef = fields.get("message_definition", b"").decode("utf-8", "replace")
        return _Ros1Connection(
            conn_id,
            _normalize_topic(topic),
            _normalize_msgtype(msgtype),
            MessageDefinition(MessageDefinitionFormat.MSG, msgdef),
            rank,
        )

    def _read_chunk_info(self) -> _Ros1ChunkInfo:
        what = "a chunk info record"
        header = self._read_header(what)
        self._expect_op(header, _OP_CHUNK_INFO, what)
        version = self._field(header, "ver", "<I", what)
        if version != 1:
            raise BagError(f"{self.path}: chunk info version {version} is not supported")
        pos = self._field(header, "chunk_pos", "<Q", what)
        count = self._field(header, "count", "<I", what)
        data_len = self._read_u32(what)
        pairs = np.frombuffer(self._read_exact(data_len, what), dtype="<u4")
        if len(pairs) != 2 * count:
            raise self._corrupt(what, "connection count list has the wrong size")
        return _Ros1ChunkInfo(
            pos, dict(zip(pairs[0::2].tolist(), pairs[1::2].tolist(), strict=True))
        )

    # ---- chunks ------------------------------------------------------------------------

    def _read_chunk(self, info: _Ros1ChunkInfo, wanted: set[int]) -> _RawChunk:
        """The chunk record as stored, and the index entries of the wanted connections."""
        what = f"the chunk at byte {info.pos}"
        if info.pos >= self.size:
            raise self._truncated(what)
        self.file.seek(info.pos)
        header = self._read_header(what)
        self._expect_op(header, _OP_CHUNK, what)
        compression = header.get("compression", b"").decode("ascii", "replace")
        size = self._field(header, "size", "<I", what)
        stored = self._read_u32(what)
        whole = self._whole() if compression == "none" else None
        data_at = -1
        if whole is None:
            raw = self._read_exact(stored, what)
        else:  # read in place from the map
            data_at, raw = self.file.tell(), b""
            if data_at + stored > min(self.size, whole.shape[0]):
                raise self._truncated(what)
            self.file.seek(stored, os.SEEK_CUR)
        entries: dict[int, np.ndarray] = {}
        for _ in info.counts:
            idx_what = f"the index data after {what}"
            idx_header = self._read_header(idx_what)
            self._expect_op(idx_header, _OP_INDEX_DATA, idx_what)
            conn = self._field(idx_header, "conn", "<I", idx_what)
            count = self._field(idx_header, "count", "<I", idx_what)
            data_len = self._read_u32(idx_what)
            if data_len != count * _INDEX_ENTRY.itemsize:
                raise self._corrupt(idx_what, "entry count and size disagree")
            if conn in wanted:
                entries[conn] = np.frombuffer(self._read_exact(data_len, idx_what), _INDEX_ENTRY)
            else:
                self.file.seek(data_len, os.SEEK_CUR)
        return _RawChunk(info, raw, compression, size, what, entries, data_at, stored)

    def _decompress(self, chunk: _RawChunk) -> np.ndarray:
        """The chunk's records as a uint8 array."""
        compression, what = chunk.compression, chunk.what
        if chunk.data_at >= 0:
            assert self._map is not None  # the chunk was read from it
            view = self._map[chunk.data_at : chunk.data_at + chunk.stored]
            if view.shape[0] != chunk.size:
                raise self._corrupt(
                    what, f"{view.shape[0]} bytes after decompression, header says {chunk.size}"
                )
            return view
        try:
            if compression == "none":
                data = chunk.raw
            elif compression == "bz2":
                data = bz2.decompress(chunk.raw)
            elif compression == "lz4":
                import lz4.frame

                data = lz4.frame.decompress(chunk.raw)
            else:
                raise BagError(
                    f"{self.path}: {what} uses compression {compression!r}; only none, bz2 "
                    "and lz4 exist in ROS1 bags"
                )
        except BagError:
            raise
        except Exception as err:
            raise self._corrupt(what, f"{compression} data does not decompress: {err}") from None
        if len(data) != chunk.size:
            raise self._corrupt(
                what, f"{len(data)} bytes after decompression, header says {chunk.size}"
            )
        return np.frombuffer(data, dtype=np.uint8)

    def _message_spans(
        self, buf: np.ndarray, offsets: np.ndarray, what: str
    ) -> tuple[np.ndarray, np.ndarray]:
        """Start and end of each message's data, given its record offset in the chunk."""
        n = len(buf)
        if np.any(offsets + 4 > n):
            raise self._corrupt(what, "an index entry points past the chunk end")
        header_len = u32_at(buf, offsets)
        starts = np.empty(len(offsets), np.int64)
        ok = np.zeros(len(offsets), bool)
        for length in np.unique(header_len).tolist():
            sel = np.flatnonzero(header_len == length)
            op_at = self._op_offset(buf, int(offsets[sel[0]]), int(length), what)
            if op_at is None:
                continue
            # Same header size + "op=\x02" at the same place: a message data record like it.
            probe = offsets[sel] + op_at - 7
            if probe.min() < 0 or probe.max() + 8 > n:
                continue
            match = (gather(buf, probe, np.dtype("u1"), 8) == _MSG_OP_FIELD).all(axis=1)
            starts[sel[match]] = offsets[sel[match]] + 4 + length
            ok[sel[match]] = True
        for i in np.flatnonzero(~ok).tolist():  # e.g. a connection record before the message
            starts[i] = self._skip_to_message(buf, int(offsets[i]), what)
        if np.any(starts + 4 > n):
            raise self._corrupt(what, "a message record is cut")
        data_len = u32_at(buf, starts)
        starts = starts + 4
        ends = starts + data_len
        if np.any(ends > n):
            raise self._corrupt(what, "a message runs past the chunk end")
        return starts, ends

    def _op_offset(self, buf: np.ndarray, offset: int, length: int, what: str) -> int | None:
        """Where the ``op`` value byte sits in a record (relative to the record) or None."""
        if offset + 4 + length > len(buf):
            raise self._corrupt(what, "a record header runs past the chunk end")
        raw = buf[offset + 4 : offset + 4 + length].tobytes()
        i = 0
        while i + 4 <= len(raw):
            (field_len,) = struct.unpack_from("<I", raw, i)
            if raw[i + 4 : i + 7] == b"op=" and field_len == 4:
                return 4 + i + 7 if raw[i + 7] == _OP_MSG_DATA else None
            i += 4 + field_len
        return None

    def _skip_to_message(self, buf: np.ndarray, offset: int, what: str) -> int:
        """Walk records from ``offset`` past connection records; return the data-length offset."""
        pos = offset
        while True:
            if pos + 4 > len(buf):
                raise self._corrupt(what, "an index entry points at no message")
            (header_len,) = struct.unpack_from("<I", buf.data, pos)
            raw = buf[pos + 4 : pos + 4 + header_len].tobytes()
            header = self._parse_header(raw, what)
            data_at = pos + 4 + header_len
            if header.get("op") == bytes([_OP_MSG_DATA]):
                return int(data_at)
            if header.get("op") != bytes([_OP_CONNECTION]) or data_at + 4 > len(buf):
                raise self._corrupt(what, "an index entry points at no message")
            (data_len,) = struct.unpack_from("<I", buf.data, data_at)
            pos = data_at + 4 + data_len

    def batches(self, topics: Sequence[str]) -> Iterator[tuple[str, Batch]]:
        """Yield the messages of ``topics``, several chunks per batch, in file order."""
        conn_topic = {conn.id: topic for topic in topics for conn in self._topic_connections[topic]}
        wanted = set(conn_topic)
        seq_base = dict.fromkeys(wanted, 0)
        pending: list[tuple[np.ndarray, dict[str, Batch], int]] = []
        pending_bytes = 0
        for info in self.chunk_infos:
            if wanted.isdisjoint(info.counts):
                continue
            chunk = self._read_chunk(info, wanted)
            buf = self._decompress(chunk)
            batches = {}
            for topic in topics:
                parts = [(c, e) for c, e in chunk.entries.items() if conn_topic[c] == topic]
                if parts:
                    batches[topic] = self._chunk_batch(buf, parts, seq_base, chunk.info)
            pending.append((buf, batches, chunk.data_at))
            pending_bytes += len(buf)
            # Decoding several chunks at once keeps the per-call numpy overhead small.
            if pending_bytes >= _BATCH_BYTES:
                yield from _merge_batches(pending, topics, self._map)
                pending, pending_bytes = [], 0
        yield from _merge_batches(pending, topics, self._map)

    def _chunk_batch(
        self,
        buf: np.ndarray,
        parts: Sequence[tuple[int, np.ndarray]],
        seq_base: dict[int, int],
        info: _Ros1ChunkInfo,
    ) -> Batch:
        """The messages of one topic in one chunk; ``parts`` are (connection, index entries)."""
        offsets = np.concatenate([e["offset"] for _, e in parts]).astype(np.int64)
        record_ns = np.concatenate(
            [e["sec"].astype(np.int64) * NS_PER_S + e["nsec"] for _, e in parts]
        )
        # rosbags' order for equal record stamps: connection rank, then chunk, then index order.
        conn_rank = np.concatenate(
            [np.full(len(e), self.connections[c].rank, np.int64) for c, e in parts]
        )
        seq = np.concatenate([seq_base[c] + np.arange(len(e), dtype=np.int64) for c, e in parts])
        for c, e in parts:
            seq_base[c] += len(e)
        starts, ends = self._message_spans(buf, offsets, f"the chunk at byte {info.pos}")
        return Batch(buf, starts, ends, record_ns, (conn_rank, seq))


def _merge_batches(
    pending: Sequence[tuple[np.ndarray, dict[str, Batch], int]],
    topics: Sequence[str],
    whole: np.ndarray | None = None,
) -> Iterator[tuple[str, Batch]]:
    """Join the chunk buffers of ``pending`` and yield one batch per topic over them.

    Each pending chunk is (its buffer, its batches, where the buffer lies in ``whole``, the
    file's map, or -1). Chunks that all lie in the map need no join: the batches index the
    map itself, each shifted by its chunk's place in the file.
    """
    if not pending:
        return
    if len(pending) == 1:
        buf, shifts = pending[0][0], [0]
    elif whole is not None and all(at >= 0 for _, _, at in pending):
        buf, shifts = whole, [at for _, _, at in pending]
    else:
        buf = np.concatenate([chunk for chunk, _, _ in pending])
        shifts = np.cumsum([0] + [len(chunk) for chunk, _, _ in pending[:-1]]).tolist()
    for topic in topics:
        parts = [
            (shift, batches[topic])
            for shift, (_, batches, _) in zip(shifts, pending, strict=True)
            if topic in batches
        ]
        if not parts:
            continue
        n_keys = len(parts[0][1].sort_keys)
        yield (
            topic,
            Batch(
                buf,
                np.concatenate([b.starts + shift for shift, b in parts]),
                np.concatenate([b.ends + shift for shift, b in parts]),
                np.concatenate([b.record_ns for _, b in parts]),
                tuple(np.concatenate([b.sort_keys[k] for _, b in parts]) for k in range(n_keys)),
            ),
        )
