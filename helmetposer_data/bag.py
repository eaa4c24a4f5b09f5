"""Read IMU and Vicon streams from ROS1 and ROS2 bags into numpy arrays.

The reader turns one topic (or all wanted topics in one pass) into plain arrays: header
stamps and record stamps in float64 seconds, acceleration in m/s^2, angular rate in rad/s,
Vicon position and a unit quaternion in scalar-first order (``q_wxyz``).

Fast path: ROS1 bags are parsed here: index records with ``np.frombuffer``, each chunk
decompressed once, chunks without a wanted topic skipped, message records located with
vectorized offset arithmetic. Fixed-layout messages are
then decoded with numpy over the raw chunk buffers: no Python object per message. The
layout of a type is compiled once from the message definition the bag carries (so custom
types such as ``vicon/Subject`` are fast too) and fields are found by name. Types whose
wanted fields lie behind a variable-length array, and big-endian or XCDR2 payloads, take
a general path through ``rosbags``' deserializer. ROS2 bags (sqlite3 or mcap) are read
through ``rosbags.rosbag2``; their CDR payloads get the same numpy decoding.

Cleaning: messages are put in record order (like ``rosbags``), then sorted by header stamp;
repeated header stamps are dropped (the first recorded one is kept); samples with NaN or
infinite values are kept but flagged ``valid == False``. Every such event is counted in
the :class:`ReadReport`.

Example:
    >>> from helmetposer_data import bag  # doctest: +SKIP
    >>> bag.list_topics("A_w.bag")  # doctest: +SKIP
    {'/livox/imu': 'sensor_msgs/msg/Imu', '/vectorNAV/IMU': 'sensor_msgs/msg/Imu', ...}
    >>> imu = bag.read_imu("A_w.bag", "/livox/imu")  # doctest: +SKIP
    >>> imu.acc_unit_detected, imu.acc.shape  # doctest: +SKIP
    ('g', (60000, 3))
"""

from __future__ import annotations

import bz2
import os
import struct
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np

__all__ = [
    "ACC_UNITS",
    "G_UNIT_MS2",
    "BagError",
    "ImuSamples",
    "ReadReport",
    "RecordedSequence",
    "ViconPoses",
    "list_topics",
    "read_imu",
    "read_sequence",
    "read_vicon",
]

#: Acceleration units ``read_imu`` accepts; ``"auto"`` detects ``"g"`` or ``"m/s^2"``.
ACC_UNITS = ("auto", "g", "m/s^2")

#: Metres per second squared in one "g" as IMU drivers (Livox) publish it: standard gravity.
G_UNIT_MS2 = 9.80665

#: Bands of the specific-force statistics that identify the unit (see _acc_unit).
_G_NORM_RANGE = (0.5, 2.0)
_MS2_NORM_RANGE = (0.5 * G_UNIT_MS2, 2.0 * G_UNIT_MS2)

_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_BATCH_BYTES = 32 << 20  # decompressed chunk bytes decoded together
_ROS2_SUFFIXES = (".db3", ".mcap")
_NS_PER_S = 1_000_000_000

# ROS1 record op codes (bag format 2.0).
_OP_MSG_DATA = 0x02
_OP_BAG_HEADER = 0x03
_OP_INDEX_DATA = 0x04
_OP_CHUNK = 0x05
_OP_CHUNK_INFO = 0x06
_OP_CONNECTION = 0x07

_POSITION_NAMES = ("position", "translation")
_ORIENTATION_NAMES = ("orientation", "rotation")
_XYZ = ("x", "y", "z")
_XYZW = ("x", "y", "z", "w")

AccUnit = Literal["auto", "g", "m/s^2"]


class BagError(ValueError):
    """A bag that cannot be read as asked: missing topic, wrong type, damaged file."""


@dataclass(frozen=True)
class ReadReport:
    """What the reader found and fixed on one topic.

    Attributes:
        path: The bag.
        topic: The topic read.
        msg_type: Its message type (ROS2 style, e.g. ``sensor_msgs/msg/Imu``).
        n_messages: Messages of the topic in the bag.
        n_unsorted: Messages whose header stamp is earlier than the previous message's
            (in record order); they were sorted into place.
        n_duplicates: Messages dropped because an earlier-recorded one had the same stamp.
        n_nonfinite: Kept samples with a NaN or infinite value (``valid`` is False there).
        n_bad_quaternion: Kept Vicon samples with a zero-norm quaternion (also not valid).
        decoder: ``"numpy"`` (fixed-layout fast path), ``"deserialize"`` (rosbags per
            message) or ``"mixed"``.
    """

    path: str
    topic: str
    msg_type: str
    n_messages: int
    n_unsorted: int
    n_duplicates: int
    n_nonfinite: int
    n_bad_quaternion: int = 0
    decoder: str = "numpy"

    def summary(self) -> str:
        """One line for logs and CLIs."""
        return (
            f"{self.topic} ({self.msg_type}): {self.n_messages} messages, "
            f"{self.n_unsorted} out of order, {self.n_duplicates} duplicate stamps dropped, "
            f"{self.n_nonfinite} non-finite, {self.n_bad_quaternion} bad quaternions "
            f"[{self.decoder}]"
        )


@dataclass(frozen=True, eq=False)
class ImuSamples:
    """One IMU topic as arrays.

    Attributes:
        topic: The topic read.
        t: (N,) header stamps [s], sorted, unique.
        t_record: (N,) bag record (receive) stamps [s] of the same messages.
        acc: (N, 3) specific force [m/s^2] (converted when recorded in g).
        gyro: (N, 3) angular rate [rad/s].
        q_wxyz: (N, 4) unit orientation quaternion when the messages carry one (rows
            without one are NaN), else None (all-zero field, or covariance[0] == -1).
        acc_unit_detected: Unit the recording was taken to be in: ``"g"`` or ``"m/s^2"``
            (detected when ``acc_unit="auto"``, else as given).
        valid: (N,) False where acc or gyro had a NaN/inf (values kept as recorded).
        report: Counts of what was found and fixed.
    """

    topic: str
    t: np.ndarray
    t_record: np.ndarray
    acc: np.ndarray
    gyro: np.ndarray
    q_wxyz: np.ndarray | None
    acc_unit_detected: str
    valid: np.ndarray
    report: ReadReport


@dataclass(frozen=True, eq=False)
class ViconPoses:
    """One motion-capture pose topic as arrays.

    Attributes:
        topic: The topic read.
        msg_type: Message type (PoseStamped, TransformStamped, ... or a custom type).
        t: (M,) header stamps [s], sorted, unique.
        t_record: (M,) bag record stamps [s].
        p: (M, 3) position p_WH [m].
        q_wxyz: (M, 4) unit quaternion q_WH, scalar first (NaN where the recorded one was
            zero or not finite).
        valid: (M,) False where position or quaternion was unusable.
        report: Counts of what was found and fixed.
    """

    topic: str
    msg_type: str
    t: np.ndarray
    t_record: np.ndarray
    p: np.ndarray
    q_wxyz: np.ndarray
    valid: np.ndarray
    report: ReadReport


@dataclass(frozen=True, eq=False)
class RecordedSequence:
    """All streams of one recording, read in one pass.

    Attributes:
        path: The bag.
        imus: IMU name (as given to :func:`read_sequence`) -> samples.
        vicon: The Vicon poses.
        topics: Every topic in the bag -> message type.
    """

    path: Path
    imus: dict[str, ImuSamples]
    vicon: ViconPoses
    topics: dict[str, str] = field(default_factory=dict)


# --------------------------------------------------------------------------------------
# Public functions
# --------------------------------------------------------------------------------------


def list_topics(path: str | os.PathLike[str]) -> dict[str, str]:
    """List the topics of a bag.

    Args:
        path: A ROS1 ``.bag`` file, or a ROS2 bag directory / ``.db3`` / ``.mcap`` file.

    Returns:
        Topic -> message type in ROS2 style (``sensor_msgs/msg/Imu``); a topic recorded
        with several types lists them joined by ``" | "``.

    Raises:
        BagError: The path is not a readable bag.
    """
    with _open_bag(path) as bag:
        return {topic: " | ".join(info.msgtypes) for topic, info in bag.topics.items()}


def read_imu(path: str | os.PathLike[str], topic: str, *, acc_unit: AccUnit = "auto") -> ImuSamples:
    """Read one ``sensor_msgs/Imu`` topic (or any type with the same field names).

    Args:
        path: The bag.
        topic: IMU topic, e.g. ``/livox/imu``.
        acc_unit: Unit the acceleration was recorded in: ``"g"``, ``"m/s^2"`` or
            ``"auto"`` (decided from the median norm: near 1 means g, near 9.8 m/s^2).

    Returns:
        The samples, acceleration converted to m/s^2.

    Raises:
        BagError: Missing topic, wrong message type, damaged bag, or an acceleration
            unit that cannot be told apart (pass ``acc_unit`` explicitly then).
    """
    _check_acc_unit(acc_unit, topic)
    with _open_bag(path) as bag:
        request = _imu_request(bag, topic)
        (decoded,) = bag.read([request])
    return _finish_imu(decoded, acc_unit)


def read_vicon(path: str | os.PathLike[str], topic: str) -> ViconPoses:
    """Read one pose topic.

    Accepted types: ``geometry_msgs/PoseStamped``, ``TransformStamped``,
    ``PoseWithCovarianceStamped``, ``nav_msgs/Odometry`` and any type (defined in the bag)
    with a header and fields named ``position``/``translation`` (x, y, z) and
    ``orientation``/``rotation`` (x, y, z, w).

    Args:
        path: The bag.
        topic: Pose topic, e.g. ``/vicon/helmet``.

    Returns:
        The poses, quaternions normalized and scalar first.

    Raises:
        BagError: Missing topic, a type without position and orientation, damaged bag.
    """
    with _open_bag(path) as bag:
        request = _vicon_request(bag, topic)
        (decoded,) = bag.read([request])
    return _finish_vicon(decoded)


def read_sequence(
    path: str | os.PathLike[str],
    imu_topics: Mapping[str, str],
    vicon_topic: str,
    *,
    acc_units: Mapping[str, AccUnit] | None = None,
) -> RecordedSequence:
    """Read several IMU topics and the Vicon topic in one pass over the bag.

    Args:
        path: The bag.
        imu_topics: IMU name -> topic, e.g. ``{"livox": "/livox/imu"}``.
        vicon_topic: Pose topic.
        acc_units: IMU name -> ``acc_unit`` (see :func:`read_imu`); missing names: auto.

    Returns:
        The IMUs under the names given, the Vicon poses and the bag's topic list.

    Raises:
        BagError: As :func:`read_imu` and :func:`read_vicon`.
    """
    units = dict(acc_units or {})
    if unknown := sorted(set(units) - set(imu_topics)):
        raise BagError(
            f"acc_units names {unknown}, which are not in imu_topics {sorted(imu_topics)}"
        )
    for name, topic in imu_topics.items():
        _check_acc_unit(units.get(name, "auto"), topic)
    with _open_bag(path) as bag:
        requests = [_imu_request(bag, topic) for topic in imu_topics.values()]
        requests.append(_vicon_request(bag, vicon_topic))
        decoded = bag.read(requests)
        topics = {topic: " | ".join(info.msgtypes) for topic, info in bag.topics.items()}
    imus = {
        name: _finish_imu(result, units.get(name, "auto"))
        for name, result in zip(imu_topics, decoded[:-1], strict=True)
    }
    return RecordedSequence(Path(path), imus, _finish_vicon(decoded[-1]), topics)


# --------------------------------------------------------------------------------------
# Requests: what to decode from a topic
# --------------------------------------------------------------------------------------

# A component is a leaf path plus an element index (non-zero only inside fixed arrays).
_Component = tuple[str, int]


@dataclass(frozen=True)
class _Request:
    """Fields wanted from one topic: output name -> components (float or stamp parts)."""

    topic: str
    msgtype: str
    outputs: dict[str, list[_Component]]


@dataclass
class _Decoded:
    """Decoded arrays of one topic, in record order."""

    path: str
    request: _Request
    record_ns: np.ndarray
    values: dict[str, np.ndarray]
    decoders: set[str]


_STAMP_OUTPUTS: dict[str, list[_Component]] = {
    "sec": [("header.stamp.sec", 0)],
    "nsec": [("header.stamp.nanosec", 0)],
}


def _imu_request(bag: _Bag, topic: str) -> _Request:
    """Resolve ``topic`` and check its type has what an IMU sample needs."""
    topic, msgtype = bag.resolve_topic(topic)
    leaves = bag.layout(topic).leaves
    names = {leaf.path for leaf in leaves}
    outputs = dict(_STAMP_OUTPUTS)
    for out, prefix in (("gyro", "angular_velocity"), ("acc", "linear_acceleration")):
        paths = [f"{prefix}.{axis}" for axis in _XYZ]
        if not set(paths) <= names:
            raise _wrong_type(bag, topic, msgtype, "an IMU (sensor_msgs/Imu) topic", prefix)
        outputs[out] = [(p, 0) for p in paths]
    if {f"orientation.{axis}" for axis in _XYZW} <= names:
        outputs["quat_xyzw"] = [(f"orientation.{axis}", 0) for axis in _XYZW]
        if "orientation_covariance" in names:
            outputs["orientation_cov0"] = [("orientation_covariance", 0)]
    _require_stamp(bag, topic, msgtype, names)
    return _Request(topic, msgtype, outputs)


def _vicon_request(bag: _Bag, topic: str) -> _Request:
    """Resolve ``topic`` and find its position and orientation fields by name."""
    topic, msgtype = bag.resolve_topic(topic)
    leaves = bag.layout(topic).leaves
    names = {leaf.path for leaf in leaves}
    position = _find_struct(leaves, _POSITION_NAMES, _XYZ)
    orientation = _find_struct(leaves, _ORIENTATION_NAMES, _XYZW)
    if position is None or orientation is None:
        missing = "position" if position is None else "orientation"
        raise _wrong_type(bag, topic, msgtype, "a pose (Vicon) topic", missing)
    _require_stamp(bag, topic, msgtype, names)
    outputs = dict(_STAMP_OUTPUTS)
    outputs["p"] = [(f"{position}.{axis}", 0) for axis in _XYZ]
    outputs["quat_xyzw"] = [(f"{orientation}.{axis}", 0) for axis in _XYZW]
    return _Request(topic, msgtype, outputs)


def _find_struct(leaves: Sequence[_Leaf], wanted: Sequence[str], axes: Sequence[str]) -> str | None:
    """First nested field named one of ``wanted`` that has numeric ``axes`` children."""
    numeric = {leaf.path for leaf in leaves if leaf.kind == "prim" and leaf.count == 1}
    for leaf in leaves:
        prefix, _, last = leaf.path.rpartition(".")
        if last != axes[0] or prefix.rpartition(".")[2] not in wanted:
            continue
        if all(f"{prefix}.{axis}" in numeric for axis in axes):
            return prefix
    return None


def _require_stamp(bag: _Bag, topic: str, msgtype: str, names: set[str]) -> None:
    """Fail unless the type has a ``header.stamp``."""
    if not {"header.stamp.sec", "header.stamp.nanosec"} <= names:
        raise _wrong_type(bag, topic, msgtype, "a stamped message", "header.stamp")


def _wrong_type(bag: _Bag, topic: str, msgtype: str, need: str, missing: str) -> BagError:
    """The error for a topic whose type lacks a field the request needs."""
    return BagError(
        f"{bag.path}: topic {topic!r} has type {msgtype}, which has no {missing!r} field, so "
        f"it is not {need}. Topics in this bag:\n{bag.describe_topics()}"
    )


def _check_acc_unit(acc_unit: str, topic: str) -> None:
    if acc_unit not in ACC_UNITS:
        raise BagError(f"acc_unit={acc_unit!r} for {topic!r}: choose one of {list(ACC_UNITS)}")


# --------------------------------------------------------------------------------------
# Post-processing: order, stamps, units, validity
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Cleaned:
    """Index arrays that put decoded messages in stamp order without duplicates."""

    keep: np.ndarray
    t: np.ndarray
    n_unsorted: int
    n_duplicates: int


def _clean_order(decoded: _Decoded) -> _Cleaned:
    """Sort by header stamp (stable on record order) and drop repeated stamps."""
    sec = decoded.values["sec"][:, 0].astype(np.int64)
    nsec = decoded.values["nsec"][:, 0].astype(np.int64)
    if len(sec) == 0:
        raise BagError(
            f"{decoded.path}: topic {decoded.request.topic!r} has no messages; "
            "check the topic name (see list_topics) or the recording"
        )
    stamp_ns = sec * _NS_PER_S + nsec
    n_unsorted = int(np.count_nonzero(np.diff(stamp_ns) < 0))
    order = np.argsort(stamp_ns, kind="stable")
    t = _seconds(sec[order], nsec[order])
    # Two stamps closer than float64 resolution would break "unique", so dedupe on t itself.
    first = np.concatenate(([True], np.diff(t) > 0))
    return _Cleaned(order[first], t[first], n_unsorted, int(np.count_nonzero(~first)))


def _seconds(sec: np.ndarray, nsec: np.ndarray) -> np.ndarray:
    """Header stamp parts -> float64 seconds (sec + nsec * 1e-9)."""
    return sec.astype(np.float64) + nsec.astype(np.float64) * 1e-9


def _finish_imu(decoded: _Decoded, acc_unit: str) -> ImuSamples:
    """Turn decoded IMU fields into :class:`ImuSamples`."""
    request = decoded.request
    cleaned = _clean_order(decoded)
    keep = cleaned.keep
    acc = decoded.values["acc"][keep]
    gyro = decoded.values["gyro"][keep]
    valid = np.isfinite(acc).all(axis=1) & np.isfinite(gyro).all(axis=1)
    unit = _acc_unit(acc[valid], acc_unit, decoded)
    if unit == "g":
        acc = acc * G_UNIT_MS2
    q_wxyz = None
    if "quat_xyzw" in decoded.values:
        cov0 = decoded.values.get("orientation_cov0")
        q_wxyz = _imu_orientation(
            decoded.values["quat_xyzw"][keep], None if cov0 is None else cov0[keep, 0]
        )
    report = _report(decoded, cleaned, n_nonfinite=int(np.count_nonzero(~valid)))
    return ImuSamples(
        topic=request.topic,
        t=cleaned.t,
        t_record=decoded.record_ns[keep] / _NS_PER_S,
        acc=acc,
        gyro=gyro,
        q_wxyz=q_wxyz,
        acc_unit_detected=unit,
        valid=valid,
        report=report,
    )


def _acc_unit(acc: np.ndarray, acc_unit: str, decoded: _Decoded) -> str:
    """The unit to read acceleration in: given, or detected from the data.

    Two statistics must agree: the norm of the mean specific force (gravity dominates it
    whenever the sensor stays roughly upright, whatever the motion) and the median norm
    (robust for a sensor that turns a lot). Running heads read a median of about 0.65 g,
    so the accepted bands are wide (0.5-2 of the unit); they are 2.5x apart, so the two
    units cannot be confused.
    """
    if acc_unit != "auto":
        return acc_unit
    where = f"{decoded.path}: topic {decoded.request.topic!r}"
    if len(acc) == 0:
        raise BagError(f"{where}: no finite acceleration sample to detect the unit from")
    mean_norm = float(np.linalg.norm(acc.mean(axis=0)))
    median = float(np.median(np.linalg.norm(acc, axis=1)))
    stats = (mean_norm, median)
    if all(_G_NORM_RANGE[0] <= x <= _G_NORM_RANGE[1] for x in stats):
        return "g"
    if all(_MS2_NORM_RANGE[0] <= x <= _MS2_NORM_RANGE[1] for x in stats):
        return "m/s^2"
    raise BagError(
        f"{where}: cannot tell the acceleration unit: the norm of the mean is {mean_norm:.4g} "
        f"and the median norm is {median:.4g}; both should be near 1 (g) or near "
        f"{G_UNIT_MS2:.3g} (m/s^2). Pass acc_unit='g' or acc_unit='m/s^2' "
        "(--acc-unit NAME=g on the command line)."
    )


def _imu_orientation(quat_xyzw: np.ndarray, cov0: np.ndarray | None) -> np.ndarray | None:
    """Scalar-first unit quaternions, or None when the IMU publishes no orientation."""
    norm = np.linalg.norm(quat_xyzw, axis=1)
    present = np.isfinite(norm) & (norm > 0)
    if cov0 is not None:
        present &= cov0 != -1.0  # REP 145: covariance[0] == -1 means "no estimate"
    if not present.any():
        return None
    return _unit_wxyz(quat_xyzw, norm, present)


def _unit_wxyz(quat_xyzw: np.ndarray, norm: np.ndarray, use: np.ndarray) -> np.ndarray:
    """ROS ``x, y, z, w`` to normalised ``w, x, y, z`` where ``use``, NaN elsewhere."""
    q_wxyz = np.full((len(quat_xyzw), 4), np.nan)
    q_wxyz[use] = quat_xyzw[use][:, [3, 0, 1, 2]] / norm[use, None]
    return q_wxyz


def _report(
    decoded: _Decoded, cleaned: _Cleaned, n_nonfinite: int, n_bad_quaternion: int = 0
) -> ReadReport:
    """The reader's counts for one topic."""
    return ReadReport(
        path=decoded.path,
        topic=decoded.request.topic,
        msg_type=decoded.request.msgtype,
        n_messages=len(decoded.record_ns),
        n_unsorted=cleaned.n_unsorted,
        n_duplicates=cleaned.n_duplicates,
        n_nonfinite=n_nonfinite,
        n_bad_quaternion=n_bad_quaternion,
        decoder=_decoder_name(decoded.decoders),
    )


def _finish_vicon(decoded: _Decoded) -> ViconPoses:
    """Turn decoded pose fields into :class:`ViconPoses`."""
    request = decoded.request
    cleaned = _clean_order(decoded)
    keep = cleaned.keep
    p = decoded.values["p"][keep]
    quat = decoded.values["quat_xyzw"][keep]
    finite = np.isfinite(p).all(axis=1) & np.isfinite(quat).all(axis=1)
    norm = np.linalg.norm(quat, axis=1)
    good_quat = finite & (norm > 0)
    q_wxyz = _unit_wxyz(quat, norm, good_quat)
    report = _report(
        decoded,
        cleaned,
        n_nonfinite=int(np.count_nonzero(~finite)),
        n_bad_quaternion=int(np.count_nonzero(finite & ~good_quat)),
    )
    return ViconPoses(
        topic=request.topic,
        msg_type=request.msgtype,
        t=cleaned.t,
        t_record=decoded.record_ns[keep] / _NS_PER_S,
        p=p,
        q_wxyz=q_wxyz,
        valid=good_quat,
        report=report,
    )


def _decoder_name(decoders: set[str]) -> str:
    if len(decoders) == 1:
        return next(iter(decoders))
    return "mixed" if decoders else "numpy"


# --------------------------------------------------------------------------------------
# Message layouts: compiled once per topic from the bag's message definitions
# --------------------------------------------------------------------------------------

_PRIMITIVES = {
    "bool": "u1",
    "byte": "u1",
    "char": "u1",
    "int8": "i1",
    "uint8": "u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "int64": "<i8",
    "uint64": "<u8",
    "float32": "<f4",
    "float64": "<f8",
}


@dataclass(frozen=True)
class _Leaf:
    """One flattened field: a primitive (or fixed array of them), a string, or a stop.

    A ``stop`` is a field of variable size (a sequence) that the fast path cannot step
    over; leaves after it are listed (so fields can be found by name) but flagged.
    """

    path: str
    kind: Literal["prim", "string", "stop"]
    dtype: np.dtype | None = None
    count: int = 1
    after_stop: bool = False


@dataclass(frozen=True)
class _Layout:
    """Flattened fields of one message type plus the store to deserialize it with."""

    msgtype: str
    leaves: tuple[_Leaf, ...]
    typestore: Any
    cdr: bool

    @cached_property
    def index(self) -> dict[str, int]:
        """Leaf path -> position in ``leaves``."""
        return {leaf.path: i for i, leaf in enumerate(self.leaves)}


def _flatten(fielddefs: Mapping[str, Any], msgtype: str) -> list[_Leaf]:
    """Flatten a message type into leaves in wire order."""
    from rosbags.interfaces import Nodetype

    leaves: list[_Leaf] = []
    stopped = False

    def add(leaf: _Leaf) -> None:
        nonlocal stopped
        leaves.append(_Leaf(leaf.path, leaf.kind, leaf.dtype, leaf.count, after_stop=stopped))
        stopped = stopped or leaf.kind == "stop"

    def walk_type(typename: str, prefix: str) -> None:
        for name, desc in fielddefs[typename][1]:
            walk_desc(desc, f"{prefix}{name}")

    def walk_desc(desc: Any, path: str) -> None:
        nodetype, detail = desc
        if nodetype == Nodetype.NAME:
            walk_type(detail, f"{path}.")
        elif nodetype == Nodetype.BASE:
            base = detail[0]
            if base == "string":
                add(_Leaf(path, "string"))
            elif base in _PRIMITIVES:
                add(_Leaf(path, "prim", np.dtype(_PRIMITIVES[base])))
            else:
                add(_Leaf(path, "stop"))
        elif nodetype == Nodetype.ARRAY:
            (sub_type, sub_detail), length = detail
            if sub_type == Nodetype.BASE and sub_detail[0] in _PRIMITIVES:
                add(_Leaf(path, "prim", np.dtype(_PRIMITIVES[sub_detail[0]]), length))
            else:
                for i in range(length):
                    walk_desc((sub_type, sub_detail), f"{path}[{i}]")
        else:  # a sequence: its size is only known message by message
            add(_Leaf(path, "stop"))

    walk_type(msgtype, "")
    return leaves


def _compile(connections: Sequence[Any], msgtype: str, is_ros2: bool) -> tuple[Any, tuple]:
    """Typestore and flattened leaves of ``msgtype`` from the definition the bag embeds."""
    from rosbags.interfaces import MessageDefinitionFormat

    for connection in connections:
        msgdef = connection.msgdef
        if msgdef.format != MessageDefinitionFormat.NONE and msgdef.data:
            return _compile_definition(msgtype, msgdef.format.name, msgdef.data, is_ros2)
    return _compile_definition(msgtype, "NONE", "", is_ros2)


@lru_cache(maxsize=64)
def _compile_definition(msgtype: str, fmt: str, data: str, is_ros2: bool) -> tuple[Any, tuple]:
    """Cached: every bag of a dataset carries the same few definitions."""
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    if fmt == "MSG":
        store.register(get_types_from_msg(data, msgtype))
    elif fmt == "IDL":
        sep = "=" * 80 + "\n"
        if data.startswith(f"{sep}IDL: "):
            for part in data.split(sep)[1:]:
                store.register(get_types_from_idl(part.split("\n", 1)[1]))
        else:
            store.register(get_types_from_idl(data))
    else:  # no definition in the bag: the standard ones of its ROS generation
        store = get_typestore(Stores.LATEST if is_ros2 else Stores.ROS1_NOETIC)
        if msgtype not in store.fielddefs:
            raise KeyError(msgtype)
    return store, tuple(_flatten(store.fielddefs, msgtype))


# --------------------------------------------------------------------------------------
# Decoding a batch of raw messages (one chunk, or all messages of a ROS2 topic)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Batch:
    """Serialized messages of one topic inside one byte buffer.

    Attributes:
        buf: uint8 buffer (a decompressed chunk, or the joined messages).
        starts: (n,) int64 offset of each message's serialized data in ``buf``.
        ends: (n,) int64 end offsets.
        record_ns: (n,) int64 record stamps.
        sort_keys: Secondary keys (most significant first) that reproduce rosbags'
            message order for equal record stamps.
    """

    buf: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    record_ns: np.ndarray
    sort_keys: tuple[np.ndarray, ...]


def _u32_at(buf: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Little-endian uint32 at arbitrary byte offsets (vectorized)."""
    return _gather(buf, pos, np.dtype("<u4"), 1)[:, 0].astype(np.int64)


def _gather(buf: np.ndarray, pos: np.ndarray, dtype: np.dtype, count: int) -> np.ndarray:
    """``count`` values of ``dtype`` at each byte offset in ``pos``: an (n, count) array."""
    nbytes = dtype.itemsize * count
    records = np.ndarray(
        shape=(len(buf) - nbytes + 1,), dtype=np.dtype((np.void, nbytes)), buffer=buf, strides=(1,)
    )
    return records[pos].view(dtype).reshape(len(pos), count)


def _align(rel: Any, size: int) -> Any:
    return (rel + size - 1) // size * size


def _locate(
    layout: _Layout, batch: _Batch, wanted: set[str], mismatch: Callable[[int], BagError]
) -> dict[str, Any]:
    """Byte offsets of the wanted leaves in each message of the batch (vectorized walk).

    Raises:
        BagError: A message is shorter or longer than its definition says (built by
            ``mismatch`` from the index of the first such message).
    """
    base = batch.starts + 4 if layout.cdr else batch.starts  # CDR: 4-byte encapsulation
    size = batch.ends - base
    rel: Any = 0  # an int until the first string, then an array
    found: dict[str, Any] = {}
    last_end: Any = 0
    complete = True
    for leaf in layout.leaves:
        if leaf.kind == "stop":
            complete = False
            break
        if leaf.kind == "prim":
            assert leaf.dtype is not None
            if layout.cdr and leaf.dtype.itemsize > 1:
                rel = _align(rel, leaf.dtype.itemsize)
            if leaf.path in wanted:
                found[leaf.path] = rel
            rel = rel + leaf.dtype.itemsize * leaf.count
            if leaf.path in wanted:
                last_end = rel
        else:
            if layout.cdr:
                rel = _align(rel, 4)
            _check_fits(rel + 4, size, mismatch)
            rel = rel + 4 + _u32_at(batch.buf, base + rel)
    _check_fits(last_end, size, mismatch)
    if complete:
        _check_complete(rel, size, layout.cdr, mismatch)
    return {path: base + rel_pos for path, rel_pos in found.items()}


def _check_fits(end: Any, size: np.ndarray, mismatch: Callable[[int], BagError]) -> None:
    bad = np.flatnonzero(np.asarray(end) > size)
    if len(bad):
        raise mismatch(int(bad[0]))


def _check_complete(
    end: Any, size: np.ndarray, cdr: bool, mismatch: Callable[[int], BagError]
) -> None:
    """The walk must end where the message ends (CDR may add up to 7 padding bytes)."""
    extra = size - end
    bad = np.flatnonzero((extra < 0) | (extra > (7 if cdr else 0)))
    if len(bad):
        raise mismatch(int(bad[0]))


def _decode_fast(
    layout: _Layout, batch: _Batch, request: _Request, mismatch: Callable[[int], BagError]
) -> dict[str, np.ndarray]:
    """Decode the requested outputs with numpy (fixed-layout path)."""
    wanted = {path for comps in request.outputs.values() for path, _ in comps}
    positions = _locate(layout, batch, wanted, mismatch)
    index = layout.index
    out: dict[str, np.ndarray] = {}
    for name, comps in request.outputs.items():
        out[name] = _gather_output(layout, batch.buf, positions, index, comps)
    return out


def _gather_output(
    layout: _Layout,
    buf: np.ndarray,
    positions: Mapping[str, Any],
    index: Mapping[str, int],
    comps: Sequence[_Component],
) -> np.ndarray:
    """Gather one output: in one go when its components are adjacent in the wire format."""
    leaves = [layout.leaves[index[path]] for path, _ in comps]
    dtype = leaves[0].dtype
    assert dtype is not None
    first_path, first_elem = comps[0]
    start = positions[first_path] + first_elem * dtype.itemsize
    if _adjacent(comps, leaves, index):
        values = _gather(buf, start, dtype, len(comps))
    else:
        columns = []
        for (path, elem), leaf in zip(comps, leaves, strict=True):
            assert leaf.dtype is not None
            columns.append(
                _gather(buf, positions[path] + elem * leaf.dtype.itemsize, leaf.dtype, 1)
            )
        values = np.concatenate([c.astype(np.float64) for c in columns], axis=1)
    if values.dtype.kind == "f":
        return values.astype(np.float64, copy=False)
    return values.astype(np.int64)


def _adjacent(
    comps: Sequence[_Component], leaves: Sequence[_Leaf], index: Mapping[str, int]
) -> bool:
    """True when the components follow each other without gaps and share one dtype."""
    for (prev_path, prev_elem), (path, elem), prev_leaf, leaf in zip(
        comps, comps[1:], leaves, leaves[1:], strict=False
    ):
        if leaf.dtype != prev_leaf.dtype:
            return False
        same_array = path == prev_path and elem == prev_elem + 1
        next_leaf = (
            index[path] == index[prev_path] + 1 and elem == 0 and prev_elem == prev_leaf.count - 1
        )
        if not (same_array or next_leaf):
            return False
    return True


def _fast_possible(layout: _Layout, request: _Request) -> bool:
    """True when every wanted leaf comes before the first variable-size field."""
    index = layout.index
    return all(
        not layout.leaves[index[path]].after_stop
        for comps in request.outputs.values()
        for path, _ in comps
    )


def _decode_generic(layout: _Layout, batch: _Batch, request: _Request) -> dict[str, np.ndarray]:
    """Decode with rosbags' deserializer, one message at a time (the general path)."""
    from rosbags.typesys.base import normalize_fieldname

    deserialize = (
        layout.typestore.deserialize_cdr if layout.cdr else layout.typestore.deserialize_ros1
    )
    getters = {
        name: [_attribute_getter(path, elem, normalize_fieldname) for path, elem in comps]
        for name, comps in request.outputs.items()
    }
    rows: dict[str, list[list[float]]] = {name: [] for name in request.outputs}
    raw = batch.buf.tobytes() if isinstance(batch.buf, np.ndarray) else bytes(batch.buf)
    for start, end in zip(batch.starts.tolist(), batch.ends.tolist(), strict=True):
        msg = deserialize(raw[start:end], layout.msgtype)
        for name, funcs in getters.items():
            rows[name].append([func(msg) for func in funcs])
    out = {}
    for name, values in rows.items():
        dtype = np.int64 if name in _STAMP_OUTPUTS else np.float64
        out[name] = np.array(values, dtype=dtype).reshape(len(values), len(getters[name]))
    return out


def _attribute_getter(
    path: str, elem: int, normalize: Callable[[str], str]
) -> Callable[[Any], Any]:
    """A function reading ``path`` (dotted, ``[i]`` for fixed arrays) from a message."""
    steps: list[str | int] = []
    for part in path.split("."):
        name, _, rest = part.partition("[")
        steps.append(normalize(name))
        if rest:
            steps.append(int(rest.rstrip("]")))

    def get(msg: Any) -> Any:
        value = msg
        for step in steps:
            value = value[step] if isinstance(step, int) else getattr(value, step)
        if isinstance(value, (np.ndarray, list, tuple)):
            return value[elem]
        return value

    return get


# --------------------------------------------------------------------------------------
# Bags: a common interface over the ROS1 parser and rosbags' ROS2 reader
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _TopicInfo:
    msgtypes: tuple[str, ...]
    connections: tuple[Any, ...]
    count: int


class _Bag:
    """An open bag: topics, layouts, and a one-pass read of several topics."""

    is_ros2: bool = False

    def __init__(self, path: Path) -> None:
        self.path = path
        self.topics: dict[str, _TopicInfo] = {}
        self._layouts: dict[str, _Layout] = {}

    def close(self) -> None:  # pragma: no cover - overridden
        """Release the file."""

    def describe_topics(self) -> str:
        """The bag's topics, one per line, for error messages."""
        if not self.topics:
            return "  (none: the bag has no topics)"
        return "\n".join(
            f"  {topic}  {' | '.join(info.msgtypes)}  ({info.count} messages)"
            for topic, info in sorted(self.topics.items())
        )

    def resolve_topic(self, topic: str) -> tuple[str, str]:
        """The bag's spelling of ``topic`` (leading slash optional) and its one type."""
        candidates = [topic, "/" + topic.lstrip("/"), topic.lstrip("/")]
        found = next((name for name in candidates if name in self.topics), None)
        if found is None:
            raise BagError(
                f"{self.path}: no topic {topic!r}. Topics in this bag:\n{self.describe_topics()}"
            )
        msgtypes = self.topics[found].msgtypes
        if len(msgtypes) != 1:
            raise BagError(
                f"{self.path}: topic {found!r} was recorded with several message types "
                f"({', '.join(msgtypes)}); this reader needs one type per topic"
            )
        return found, msgtypes[0]

    def layout(self, topic: str) -> _Layout:
        """The compiled layout of the topic's message type (cached)."""
        if topic not in self._layouts:
            info = self.topics[topic]
            msgtype = info.msgtypes[0]
            try:
                store, leaves = _compile(info.connections, msgtype, self.is_ros2)
            except KeyError as err:
                raise BagError(
                    f"{self.path}: topic {topic!r}: the bag carries no usable definition of "
                    f"{msgtype} (missing type {err.args[0]!r})"
                ) from None
            except Exception as err:
                raise BagError(
                    f"{self.path}: topic {topic!r}: the message definition of {msgtype} stored "
                    f"in the bag could not be parsed ({type(err).__name__}: {err})"
                ) from None
            self._layouts[topic] = _Layout(msgtype, leaves, store, self.is_ros2)
        return self._layouts[topic]

    def read(self, requests: Sequence[_Request]) -> list[_Decoded]:
        """Decode all requests in one pass over the bag (a topic may be asked for twice)."""
        accumulators = [_Accumulator(self, r, self.layout(r.topic)) for r in requests]
        by_topic: dict[str, list[_Accumulator]] = {}
        for accumulator in accumulators:
            by_topic.setdefault(accumulator.request.topic, []).append(accumulator)
        for topic, batch in self.batches(list(by_topic)):
            for accumulator in by_topic[topic]:
                accumulator.add(batch)
        return [accumulator.finish() for accumulator in accumulators]

    def batches(self, topics: Sequence[str]) -> Iterator[tuple[str, _Batch]]:
        """Yield (topic, batch) for every message of ``topics``."""
        raise NotImplementedError  # pragma: no cover


class _Accumulator:
    """Decodes the batches of one topic and puts the results in record order."""

    def __init__(self, bag: _Bag, request: _Request, layout: _Layout) -> None:
        self.bag = bag
        self.request = request
        self.layout = layout
        self.fast = _fast_possible(layout, request)
        self.parts: list[dict[str, np.ndarray]] = []
        self.record_ns: list[np.ndarray] = []
        self.sort_keys: list[tuple[np.ndarray, ...]] = []
        self.decoders: set[str] = set()

    def add(self, batch: _Batch) -> None:
        if len(batch.starts) == 0:
            return
        use_fast = self.fast and (not self.layout.cdr or _all_plain_cdr_le(batch))
        try:
            if use_fast:
                values = _decode_fast(self.layout, batch, self.request, self._mismatch(batch))
            else:
                values = _decode_generic(self.layout, batch, self.request)
        except BagError:
            raise
        except Exception as err:
            raise BagError(
                f"{self.bag.path}: topic {self.request.topic!r}: could not decode a "
                f"{self.request.msgtype} message ({type(err).__name__}: {err})"
            ) from None
        self.decoders.add("numpy" if use_fast else "deserialize")
        self.parts.append(values)
        self.record_ns.append(batch.record_ns)
        self.sort_keys.append(batch.sort_keys)

    def _mismatch(self, batch: _Batch) -> Callable[[int], BagError]:
        """Builds the error for message ``i`` of ``batch`` not fitting its definition."""

        def error(i: int) -> BagError:
            return BagError(
                f"{self.bag.path}: topic {self.request.topic!r}: a message of "
                f"{int(batch.ends[i] - batch.starts[i])} bytes does not match the "
                f"{self.request.msgtype} definition stored in the bag; the file is damaged "
                "or the recorder wrote another type than it declared"
            )

        return error

    def finish(self) -> _Decoded:
        """Concatenate the batches in the order rosbags yields messages."""
        names = list(self.request.outputs)
        if not self.parts:
            empty = {
                name: np.zeros((0, len(comps)), dtype=np.int64 if name in _STAMP_OUTPUTS else float)
                for name, comps in self.request.outputs.items()
            }
            return _Decoded(str(self.bag.path), self.request, np.zeros(0, np.int64), empty, set())
        record_ns = np.concatenate(self.record_ns)
        keys = [np.concatenate(k) for k in zip(*self.sort_keys, strict=True)]
        values = {name: np.concatenate([p[name] for p in self.parts]) for name in names}
        order = np.lexsort((*reversed(keys), record_ns))
        if np.any(np.diff(order) != 1):  # usual case: the file is already in record order
            values = {name: value[order] for name, value in values.items()}
            record_ns = record_ns[order]
        return _Decoded(str(self.bag.path), self.request, record_ns, values, self.decoders)


def _all_plain_cdr_le(batch: _Batch) -> bool:
    """True when every message starts with the CDR_LE encapsulation header (00 01).

    Big-endian and XCDR2 payloads (other alignment rules) go to rosbags' deserializer.
    """
    if np.any(batch.ends - batch.starts < 4):
        return False
    return bool(np.all((batch.buf[batch.starts] == 0) & (batch.buf[batch.starts + 1] == 1)))


@contextmanager
def _open_bag(path: str | os.PathLike[str]) -> Iterator[_Bag]:
    """Open a ROS1 or ROS2 bag; every library failure becomes a :class:`BagError`."""
    bag_path = Path(path).expanduser()
    if not bag_path.exists():
        raise BagError(f"{bag_path}: no such file or directory")
    if bag_path.is_dir() and not (bag_path / "metadata.yaml").is_file():
        raise BagError(
            f"{bag_path}: a directory without metadata.yaml is not a ROS2 bag; pass a ROS1 "
            ".bag file, a ROS2 bag directory, or its .db3/.mcap file"
        )
    bag: _Bag
    try:
        if bag_path.is_dir() or bag_path.suffix in _ROS2_SUFFIXES:
            bag = _Ros2Bag(bag_path)
        else:
            bag = _Ros1Bag(bag_path)
    except BagError:
        raise
    except Exception as err:
        raise BagError(f"{bag_path}: cannot open as a bag ({type(err).__name__}: {err})") from None
    try:
        yield bag
    except (BagError, MemoryError):
        raise
    except Exception as err:
        raise BagError(f"{bag_path}: reading failed ({type(err).__name__}: {err})") from err
    finally:
        bag.close()


# --------------------------------------------------------------------------------------
# ROS1: bag format 2.0, parsed here so that the index and records are read with numpy
# --------------------------------------------------------------------------------------

_INDEX_ENTRY = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])


@dataclass(frozen=True)
class _Ros1Connection:
    id: int
    topic: str
    msgtype: str
    msgdef: Any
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


def _normalize_msgtype(name: str) -> str:
    """``sensor_msgs/Imu`` -> ``sensor_msgs/msg/Imu`` (ROS2 style, like rosbags)."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def _normalize_topic(name: str) -> str:
    """Collapse repeated slashes, keep a leading one (as rosbags does)."""
    return ("/" if name.startswith("/") else "") + "/".join(x for x in name.split("/") if x)


class _Ros1Bag(_Bag):
    """A ROS1 bag (format 2.0): plain, bz2 or lz4 chunks, in any order."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self.file: BinaryIO = path.open("rb")
        self.size = path.stat().st_size
        try:
            self.connections, self.chunk_infos = self._read_index()
        except BaseException:
            self.file.close()
            raise
        counts: dict[int, int] = {}
        for info in self.chunk_infos:
            for conn, count in info.counts.items():
                counts[conn] = counts.get(conn, 0) + count
        grouped: dict[str, list[_Ros1Connection]] = {}
        for conn in self.connections.values():
            grouped.setdefault(conn.topic, []).append(conn)
        self.topics = {
            topic: _TopicInfo(
                tuple(sorted({c.msgtype for c in conns})),
                tuple(conns),
                sum(counts.get(c.id, 0) for c in conns),
            )
            for topic, conns in grouped.items()
        }

    def close(self) -> None:
        self.file.close()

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
        return struct.unpack("<I", self._read_exact(4, what))[0]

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

    def _field(self, header: dict[str, bytes], name: str, fmt: str, what: str) -> Any:
        value = header.get(name)
        if value is None or len(value) != struct.calcsize(fmt):
            raise self._corrupt(what, f"field {name!r} missing or malformed")
        return struct.unpack(fmt, value)[0]

    def _expect_op(self, header: dict[str, bytes], op: int, what: str) -> None:
        have = header.get("op")
        if have != bytes([op]):
            raise self._corrupt(what, f"expected record op {op:#04x}, found {have!r}")

    # ---- bag header and index ----------------------------------------------------------

    def _read_index(self) -> tuple[dict[int, _Ros1Connection], list[_Ros1ChunkInfo]]:
        if self.size == 0:
            raise BagError(f"{self.path}: the file is empty (0 bytes); it is not a bag")
        magic = self.file.read(len(_ROS1_MAGIC))
        if magic != _ROS1_MAGIC:
            if magic.startswith(b"#ROSBAG V"):
                version = magic.decode("ascii", "replace").strip()
                raise BagError(
                    f"{self.path}: {version!r} bags are not supported; only ROS bag format "
                    "2.0 (ROS1 since 2010) is. Migrate it with `rosbag reindex` on ROS1."
                )
            raise BagError(
                f"{self.path}: not a ROS1 bag (it starts with {magic[:16]!r}, expected "
                f"{_ROS1_MAGIC!r}); for ROS2 pass the bag directory or its .db3/.mcap file"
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
        raw = self._read_exact(self._read_u32(what), what)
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
        return _RawChunk(info, raw, compression, size, what, entries)

    def _decompress(self, chunk: _RawChunk) -> np.ndarray:
        """The chunk's records as a uint8 array."""
        compression, what = chunk.compression, chunk.what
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
        header_len = _u32_at(buf, offsets)
        starts = np.empty(len(offsets), np.int64)
        ok = np.zeros(len(offsets), bool)
        for length in np.unique(header_len).tolist():
            sel = np.flatnonzero(header_len == length)
            op_at = self._op_offset(buf, int(offsets[sel[0]]), int(length), what)
            if op_at is None:
                continue
            # Same header size + "op=\x02" at the same place: a message data record like it.
            pattern = np.frombuffer(struct.pack("<I", 4) + b"op=" + bytes([_OP_MSG_DATA]), np.uint8)
            probe = offsets[sel] + op_at - 7
            if probe.min() < 0 or probe.max() + 8 > n:
                continue
            match = (_gather(buf, probe, np.dtype("u1"), 8) == pattern).all(axis=1)
            starts[sel[match]] = offsets[sel[match]] + 4 + length
            ok[sel[match]] = True
        for i in np.flatnonzero(~ok).tolist():  # e.g. a connection record before the message
            starts[i] = self._skip_to_message(buf, int(offsets[i]), what)
        if np.any(starts + 4 > n):
            raise self._corrupt(what, "a message record is cut")
        data_len = _u32_at(buf, starts)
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
            (header_len,) = struct.unpack_from("<I", buf, pos)
            raw = buf[pos + 4 : pos + 4 + header_len].tobytes()
            header = self._parse_header(raw, what)
            data_at = pos + 4 + header_len
            if header.get("op") == bytes([_OP_MSG_DATA]):
                return data_at
            if header.get("op") != bytes([_OP_CONNECTION]) or data_at + 4 > len(buf):
                raise self._corrupt(what, "an index entry points at no message")
            (data_len,) = struct.unpack_from("<I", buf, data_at)
            pos = data_at + 4 + data_len

    def batches(self, topics: Sequence[str]) -> Iterator[tuple[str, _Batch]]:
        conn_topic = {conn.id: topic for topic in topics for conn in self.topics[topic].connections}
        wanted = set(conn_topic)
        seq_base = dict.fromkeys(wanted, 0)
        pending: list[tuple[np.ndarray, dict[str, _Batch]]] = []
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
            pending.append((buf, batches))
            pending_bytes += len(buf)
            # Decoding several chunks at once keeps the per-call numpy overhead small.
            if pending_bytes >= _BATCH_BYTES:
                yield from _merge_batches(pending, topics)
                pending, pending_bytes = [], 0
        yield from _merge_batches(pending, topics)

    def _chunk_batch(
        self,
        buf: np.ndarray,
        parts: Sequence[tuple[int, np.ndarray]],
        seq_base: dict[int, int],
        info: _Ros1ChunkInfo,
    ) -> _Batch:
        """The messages of one topic in one chunk; ``parts`` are (connection, index entries)."""
        offsets = np.concatenate([e["offset"] for _, e in parts]).astype(np.int64)
        record_ns = np.concatenate(
            [e["sec"].astype(np.int64) * _NS_PER_S + e["nsec"] for _, e in parts]
        )
        # rosbags' order for equal record stamps: connection rank, then chunk, then index order.
        conn_rank = np.concatenate(
            [np.full(len(e), self.connections[c].rank, np.int64) for c, e in parts]
        )
        seq = np.concatenate([seq_base[c] + np.arange(len(e), dtype=np.int64) for c, e in parts])
        for c, e in parts:
            seq_base[c] += len(e)
        starts, ends = self._message_spans(buf, offsets, f"the chunk at byte {info.pos}")
        return _Batch(buf, starts, ends, record_ns, (conn_rank, seq))


def _merge_batches(
    pending: Sequence[tuple[np.ndarray, dict[str, _Batch]]], topics: Sequence[str]
) -> Iterator[tuple[str, _Batch]]:
    """Join the chunk buffers of ``pending`` and yield one batch per topic over them."""
    if not pending:
        return
    if len(pending) == 1:
        buf, shifts = pending[0][0], [0]
    else:
        buf = np.concatenate([chunk for chunk, _ in pending])
        shifts = np.cumsum([0] + [len(chunk) for chunk, _ in pending[:-1]]).tolist()
    for topic in topics:
        parts = [
            (shift, batches[topic])
            for shift, (_, batches) in zip(shifts, pending, strict=True)
            if topic in batches
        ]
        if not parts:
            continue
        n_keys = len(parts[0][1].sort_keys)
        yield (
            topic,
            _Batch(
                buf,
                np.concatenate([b.starts + shift for shift, b in parts]),
                np.concatenate([b.ends + shift for shift, b in parts]),
                np.concatenate([b.record_ns for _, b in parts]),
                tuple(np.concatenate([b.sort_keys[k] for _, b in parts]) for k in range(n_keys)),
            ),
        )


# --------------------------------------------------------------------------------------
# ROS2: through rosbags' reader (sqlite3 or mcap), decoded as one batch per topic
# --------------------------------------------------------------------------------------


class _Ros2Bag(_Bag):
    """A ROS2 bag (directory, .db3 or .mcap) read with ``rosbags.rosbag2.Reader``."""

    is_ros2 = True

    def __init__(self, path: Path) -> None:
        from rosbags.rosbag2 import Reader

        super().__init__(path)
        self.reader = Reader(path)
        self.reader.open()
        grouped: dict[str, list[Any]] = {}
        for conn in self.reader.connections:
            grouped.setdefault(conn.topic, []).append(conn)
        self.topics = {
            topic: _TopicInfo(
                tuple(sorted({c.msgtype for c in conns})),
                tuple(conns),
                sum(c.msgcount for c in conns),
            )
            for topic, conns in grouped.items()
        }

    def close(self) -> None:
        self.reader.close()

    def batches(self, topics: Sequence[str]) -> Iterator[tuple[str, _Batch]]:
        connections = [conn for topic in topics for conn in self.topics[topic].connections]
        data: dict[str, list[bytes]] = {topic: [] for topic in topics}
        stamps: dict[str, list[int]] = {topic: [] for topic in topics}
        for conn, timestamp, raw in self.reader.messages(connections=connections):
            data[conn.topic].append(raw)
            stamps[conn.topic].append(timestamp)
        for topic in topics:
            lengths = np.fromiter((len(x) for x in data[topic]), np.int64, len(data[topic]))
            ends = np.cumsum(lengths)
            buf = np.frombuffer(b"".join(data[topic]), dtype=np.uint8)
            seq = np.arange(len(lengths))
            yield (
                topic,
                _Batch(buf, ends - lengths, ends, np.asarray(stamps[topic], np.int64), (seq,)),
            )
