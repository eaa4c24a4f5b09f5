"""HDF5 cache of prepared sequences: raw samples, Vicon, ground truth and per-window biases.

:func:`convert_bag` reads a bag once, computes the ground truth of every IMU
(:func:`helmetposer_data.groundtruth.compute_ground_truth`) and writes one HDF5 file whose
layout is documented in ``docs/SCHEMA.md``. :func:`open_sequence` reads it back as numpy
arrays in a :class:`PreparedSequence`.

Safety rules:

- A file is written under a temporary name in the destination directory and renamed into
  place, so a reader never sees a partial file and a crash leaves at most a stale temporary
  file, which the next conversion removes.
- A file lock (``A_w.h5.lock`` beside the file) serialises conversions of the same output:
  a second process waits, then finds the finished file and uses it.
- Every file carries its cache key (package version, schema version, conversion settings,
  topics, source bag sha256). A file whose key does not match is rebuilt by
  :func:`convert_bag` and refused with a :class:`CacheError` by :func:`open_sequence`; it is
  never silently used.

Example:
    >>> from helmetposer_data import convert_bag, open_sequence  # doctest: +SKIP
    >>> topics = {"livox": "/my/imu"}
    >>> path = convert_bag("walk.bag", "walk.h5", imu_topics=topics)  # doctest: +SKIP
    >>> open_sequence(path).imu("livox").bias_acc.shape  # doctest: +SKIP
    (598, 3)
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import hashlib
import json
import logging
import os
import signal
import uuid
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import h5py
import numpy as np
from filelock import FileLock, Timeout

from helmetposer_data import __version__, registry
from helmetposer_data.groundtruth import GroundTruth, GroundTruthConfig, compute_ground_truth

__all__ = [
    "DEFAULT_IMU_TOPICS",
    "DEFAULT_VICON_TOPIC",
    "SCHEMA_VERSION",
    "CacheError",
    "Moments",
    "PreparedImu",
    "PreparedSequence",
    "RawImu",
    "ViconRaw",
    "bag_sha256",
    "cache_key",
    "convert_bag",
    "open_sequence",
    "read_arrays",
    "read_moments",
    "resolve_acc_units",
    "stale_reason",
]

logger = logging.getLogger(__name__)

#: Version of the file layout in docs/SCHEMA.md; bump on any change to it.
SCHEMA_VERSION = 1

#: IMU name -> topic in the HelmetPoser bags.
DEFAULT_IMU_TOPICS: dict[str, str] = {name: imu.topic for name, imu in registry.IMUS.items()}
DEFAULT_VICON_TOPIC = registry.VICON.topic

#: Test hook: ``exit`` or ``kill`` makes the writer die right after the first IMU group is
#: written into the temporary file (``os._exit`` / SIGKILL), to prove crash safety.
CRASH_HOOK_ENV = "HELMETPOSER_CACHE_TEST_CRASH"

_LOCK_NOTICE_S = 5.0


class CacheError(RuntimeError):
    """A cache file is missing, unreadable, or built with other settings or versions."""


@dataclass(frozen=True)
class RawImu:
    """IMU samples as read from the bag (IMU clock), before any trimming.

    Attributes:
        topic: Bag topic.
        t: (N,) header stamps [s] on the IMU clock.
        t_record: (N,) bag record stamps [s].
        acc: (N,3) specific force [m/s^2] (converted from g where the bag has g).
        gyro: (N,3) angular rate [rad/s].
        valid: (N,) False where the message had a non-finite value.
        acc_unit_detected: ``"g"`` or ``"m/s^2"``: the unit found in the bag.
        report: Reader counts (messages, unsorted, duplicates, non-finite).
    """

    topic: str
    t: np.ndarray
    t_record: np.ndarray
    acc: np.ndarray
    gyro: np.ndarray
    valid: np.ndarray
    acc_unit_detected: str
    report: dict[str, Any]


class ViconRaw(NamedTuple):
    """Vicon helmet poses as read from the bag (``t, p, q_wxyz = seq.vicon``)."""

    t: np.ndarray  # (M,) header stamps [s]
    p: np.ndarray  # (M,3) p_WH [m]
    q_wxyz: np.ndarray  # (M,4) q_WH


@dataclass(frozen=True)
class Moments:
    """Count, mean and sum of squared deviations of a (n, d) sample, combinable across files.

    Attributes:
        count: Number of rows.
        mean: (d,) mean.
        m2: (d,) sum of squared deviations from the mean.
    """

    count: int
    mean: np.ndarray
    m2: np.ndarray

    @classmethod
    def of(cls, x: np.ndarray) -> Moments:
        """Moments of the rows of ``x`` (non-finite rows dropped)."""
        x = np.asarray(x, dtype=np.float64)
        x = x[np.isfinite(x).all(axis=1)]
        if x.shape[0] == 0:
            return cls(0, np.zeros(x.shape[1]), np.zeros(x.shape[1]))
        mean = x.mean(axis=0)
        return cls(int(x.shape[0]), mean, ((x - mean) ** 2).sum(axis=0))

    def combine(self, other: Moments) -> Moments:
        """Moments of the union of both samples (Chan et al. parallel update)."""
        n = self.count + other.count
        if n == 0:
            return self
        delta = other.mean - self.mean
        mean = self.mean + delta * (other.count / n)
        m2 = self.m2 + other.m2 + delta**2 * (self.count * other.count / n)
        return Moments(n, mean, m2)

    @property
    def std(self) -> np.ndarray:
        """(d,) population standard deviation."""
        return np.sqrt(self.m2 / max(self.count, 1))


@dataclass(frozen=True)
class PreparedImu:
    """Everything the cache holds for one IMU, as numpy arrays.

    Attribute names match :class:`~helmetposer_data.groundtruth.GroundTruth` where they
    overlap, so :mod:`helmetposer_data.metrics` works on both. Sample arrays ``t, acc, gyro,
    track`` cover the samples used for the ground truth (inside the Vicon span), with ``t``
    on the Vicon clock; ``windows.start/stop`` index them. Per-window arrays have K rows.

    Attributes:
        name: IMU name (``livox``, ``vectornav`` or the user's own).
        topic: Bag topic.
        t: (N,) sample times on the Vicon clock [s] (stamp - calibration.time_offset_s).
        acc: (N,3) measured specific force [m/s^2].
        gyro: (N,3) measured angular rate [rad/s].
        track: Ground-truth pose of the IMU frame at ``t`` (p_WI, q_WI, v_WI, valid, ...).
        windows: Pre-integration windows (start/stop sample indices, t0/t1).
        preint: Pre-integration at zero bias with the bias Jacobians.
        alpha_gt: (K,3) ground-truth alpha (Eq. 9) [m].
        beta_gt: (K,3) ground-truth beta [m/s].
        gamma_gt_wxyz: (K,4) ground-truth gamma.
        biases: Per-window ground-truth biases (Eq. 10) with residuals and solver figures.
        bias_acc_denoised: (K,3) denoised accelerometer bias track [m/s^2].
        bias_gyro_denoised: (K,3) denoised gyroscope bias track [rad/s].
        valid: (K,) window usable (no Vicon gap, solver converged, finite).
        imu_valid: (N,) IMU sample usable (finite, not next to an IMU dropout).
        calibration: IMU-to-helmet calibration used.
        config: Ground-truth settings the file was built with.
        acc_unit_detected: Unit found in the bag (``"g"`` or ``"m/s^2"``).
        report: Ground-truth report (counts, gaps, residual figures).
        raw: The samples as read from the bag.
        moments: Normalisation moments over the samples of valid windows (``"imu"``, 6
            channels) and over the valid windows' labels (``"bias_window"``,
            ``"bias_denoised"``, 6 channels each).
    """

    name: str
    topic: str
    t: np.ndarray
    acc: np.ndarray
    gyro: np.ndarray
    track: Any
    windows: Any
    preint: Any
    alpha_gt: np.ndarray
    beta_gt: np.ndarray
    gamma_gt_wxyz: np.ndarray
    biases: Any
    bias_acc_denoised: np.ndarray
    bias_gyro_denoised: np.ndarray
    valid: np.ndarray
    imu_valid: np.ndarray
    calibration: Any
    config: GroundTruthConfig
    acc_unit_detected: str
    report: dict[str, Any]
    raw: RawImu
    moments: dict[str, Moments] = field(default_factory=dict)

    @property
    def bias_acc(self) -> np.ndarray:
        """(K,3) per-window ground-truth accelerometer bias (Eq. 10) [m/s^2]."""
        return self.biases.bias_acc

    @property
    def bias_gyro(self) -> np.ndarray:
        """(K,3) per-window ground-truth gyroscope bias (Eq. 10) [rad/s]."""
        return self.biases.bias_gyro

    @property
    def residual_alpha(self) -> np.ndarray:
        """(K,) alpha residual after the bias fit [m]."""
        return self.biases.residual_alpha

    @property
    def residual_beta(self) -> np.ndarray:
        """(K,) beta residual after the bias fit [m/s]."""
        return self.biases.residual_beta

    @property
    def residual_gamma(self) -> np.ndarray:
        """(K,) gamma residual after the bias fit [rad]."""
        return self.biases.residual_gamma

    @property
    def n_windows(self) -> int:
        """Number of windows K."""
        return int(self.valid.shape[0])

    @property
    def n_invalid(self) -> int:
        """Number of invalid windows."""
        return int((~self.valid).sum())


@dataclass(frozen=True)
class PreparedSequence:
    """One prepared sequence read from its HDF5 file.

    Attributes:
        id: Sequence id (``A_w`` or the user's own).
        path: The HDF5 file.
        attrs: File attributes (versions, bag sha256, settings, created, ...).
        imus: IMU name -> :class:`PreparedImu`.
        vicon: Raw Vicon poses ``(t, p, q_wxyz)``.
        vicon_valid: (M,) False where a Vicon message had a non-finite value.
    """

    id: str
    path: Path
    attrs: dict[str, Any]
    imus: dict[str, PreparedImu]
    vicon: ViconRaw
    vicon_valid: np.ndarray

    def imu(self, name: str) -> PreparedImu:
        """The prepared IMU ``name`` (registry aliases such as ``"vn100"`` accepted).

        Raises:
            CacheError: The file has no such IMU.
        """
        if name in self.imus:
            return self.imus[name]
        with contextlib.suppress(registry.RegistryError):
            canonical = registry.parse_imu(name).name
            if canonical in self.imus:
                return self.imus[canonical]
        raise CacheError(
            f"{self.path}: sequence {self.id} has no IMU {name!r}; it has {sorted(self.imus)}"
        )

    @property
    def config(self) -> GroundTruthConfig:
        """Ground-truth settings the file was built with."""
        return _config_from_json(self.attrs["config_json"])


# --------------------------------------------------------------------------- keys


def bag_sha256(path: str | os.PathLike[str]) -> str:
    """Hex sha256 of a bag file, read in 1 MiB blocks.

    For a ROS2 bag directory: of its files' relative names and bytes, in sorted order.
    """
    path = Path(path)
    is_dir = path.is_dir()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if is_dir else [path]
    digest = hashlib.sha256()
    for file in files:
        if is_dir:
            digest.update(file.relative_to(path).as_posix().encode() + b"\0")
        with open(file, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def _calibration_digest(calibration: Mapping[str, Any] | None) -> str:
    """Stable digest of user-given calibrations (empty string when estimated)."""
    if not calibration:
        return ""
    parts = {name: _jsonable(dataclasses.asdict(cal)) for name, cal in sorted(calibration.items())}
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:16]


def resolve_acc_units(
    imu_topics: Mapping[str, str], acc_units: Mapping[str, str] | None = None
) -> dict[str, str]:
    """Acceleration unit to read each IMU in (``"g"``, ``"m/s^2"`` or ``"auto"``).

    An IMU whose name and topic are a HelmetPoser IMU's (``livox`` on ``/livox/imu``,
    ``vectornav`` on ``/vectorNAV/IMU``) is read in the unit the registry declares; any
    other is detected (``"auto"``). ``acc_units`` overrides both.
    """
    units = {}
    for name, topic in imu_topics.items():
        known = registry.IMUS.get(name)
        units[name] = known.acc_unit_recorded if known and known.topic == topic else "auto"
    unknown = sorted(set(acc_units or {}) - set(imu_topics))
    if unknown:
        raise CacheError(f"acc_units names {unknown}, which are not in imu_topics {imu_topics}")
    units.update(acc_units or {})
    return units


def _topics_json(
    imu_topics: Mapping[str, str], vicon_topic: str, acc_units: Mapping[str, str] | None = None
) -> str:
    units = resolve_acc_units(imu_topics, acc_units)
    return json.dumps(
        {
            "imu": dict(sorted(imu_topics.items())),
            "vicon": vicon_topic,
            "acc_units": dict(sorted(units.items())),
        }
    )


def cache_key(
    bag_sha256: str,
    config: GroundTruthConfig,
    *,
    imu_topics: Mapping[str, str] | None = None,
    vicon_topic: str = DEFAULT_VICON_TOPIC,
    calibration: Mapping[str, Any] | None = None,
    acc_units: Mapping[str, str] | None = None,
) -> str:
    """The key a cache file must carry to be used.

    It hashes the package version, :data:`SCHEMA_VERSION`, the ground-truth settings
    fingerprint, the topics and acceleration units, user-given calibrations and the source
    bag sha256.

    Returns:
        A 16-hex-digit key.
    """
    topics = DEFAULT_IMU_TOPICS if imu_topics is None else imu_topics
    parts = {
        "package_version": __version__,
        "schema_version": SCHEMA_VERSION,
        "config_fingerprint": config.fingerprint(),
        "topics": _topics_json(topics, vicon_topic, acc_units),
        "calibration": _calibration_digest(calibration),
        "bag_sha256": bag_sha256,
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:16]


def _config_from_json(text: str) -> GroundTruthConfig:
    """Settings stored in a file (unknown keys dropped: the fingerprint then differs)."""
    data = json.loads(text)
    names = {f.name for f in dataclasses.fields(GroundTruthConfig)}
    known = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in names}
    return GroundTruthConfig(**known)


def _rebuild_hint(path: Path, attrs: Mapping[str, Any]) -> str:
    bag = attrs.get("source_bag_path", "BAG")
    seq = attrs.get("sequence_id", path.stem)
    hint = f"rebuild it with `python -m helmetposer_data.prepare --bag {bag} --out {path} --force`"
    if path.parent.name == "prepared":
        hint += (
            f" or `python -m helmetposer_data.prepare --root {path.parent.parent} "
            f"--sequences {seq} --force`"
        )
    return hint


def _config_difference(stored_json: str, config: GroundTruthConfig) -> str:
    stored = json.loads(stored_json)
    current = _jsonable(config.to_dict())
    changed = [
        f"{k}: {stored.get(k)!r} -> {current.get(k)!r}"
        for k in sorted(set(stored) | set(current))
        if stored.get(k) != current.get(k)
    ]
    return ", ".join(changed) if changed else "same values, different fingerprint"


def _key_mismatch(
    attrs: Mapping[str, Any],
    *,
    config: GroundTruthConfig | None,
    topics_json: str | None,
    calibration_digest: str | None,
) -> str | None:
    """Why ``attrs`` do not match the current versions and settings (None when they match)."""
    if not attrs.get("complete", False):
        return "the file is incomplete (no 'complete' attribute)"
    if int(attrs.get("schema_version", -1)) != SCHEMA_VERSION:
        return f"schema version {attrs.get('schema_version')} != current {SCHEMA_VERSION}"
    if attrs.get("package_version") != __version__:
        return f"built by helmetposer-data {attrs.get('package_version')}, this is {__version__}"
    stored_fp = attrs.get("config_fingerprint")
    try:
        check = config or _config_from_json(attrs["config_json"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        return f"its ground-truth settings cannot be read ({exc})"
    if check.fingerprint() != stored_fp:
        return (
            "ground-truth settings differ (" + _config_difference(attrs["config_json"], check) + ")"
        )
    if topics_json is not None and json.loads(attrs.get("topics_json", "{}")) != json.loads(
        topics_json
    ):
        return f"topics differ (file {attrs.get('topics_json')}, requested {topics_json})"
    if calibration_digest is not None and attrs.get("calibration_digest", "") != calibration_digest:
        return "the given calibration differs from the one the file was built with"
    return None


def _read_attrs(path: Path) -> dict[str, Any]:
    """Root attributes of an HDF5 cache; CacheError when it cannot be read."""
    try:
        with h5py.File(path, "r") as h5:
            return {k: _from_h5_attr(v) for k, v in h5.attrs.items()}
    except OSError as exc:
        raise _unreadable_error(path, exc) from None


def stale_reason(
    path: str | os.PathLike[str],
    *,
    bag_path: str | os.PathLike[str] | None = None,
    config: GroundTruthConfig | None = None,
    imu_topics: Mapping[str, str] | None = None,
    vicon_topic: str | None = None,
    calibration: Mapping[str, Any] | None = None,
    acc_units: Mapping[str, str] | None = None,
) -> str | None:
    """Why the cache at ``path`` may not be used (None when it is fresh).

    The bag is hashed only when its size or modification time differ from those recorded.

    Args:
        path: The HDF5 cache.
        bag_path: Source bag to compare against (skipped when None or absent).
        config: Expected ground-truth settings (None: only check the file is self-consistent).
        imu_topics: Expected IMU topics (None: not checked).
        vicon_topic: Expected Vicon topic (with ``imu_topics``).
        calibration: Expected user-given calibration (None: not checked).
        acc_units: Explicit acceleration units (with ``imu_topics``; see
            :func:`resolve_acc_units`).
    """
    path = Path(path)
    if not path.exists():
        return "it does not exist"
    try:
        attrs = _read_attrs(path)
    except CacheError as exc:
        return str(exc)
    topics = None
    if imu_topics is not None:
        topics = _topics_json(imu_topics, vicon_topic or DEFAULT_VICON_TOPIC, acc_units)
    digest = None if calibration is None else _calibration_digest(calibration)
    reason = _key_mismatch(attrs, config=config, topics_json=topics, calibration_digest=digest)
    if reason or bag_path is None or not Path(bag_path).exists():
        return reason
    stat = Path(bag_path).stat()
    # A directory's size and mtime do not follow its files' contents: always hash it.
    if Path(bag_path).is_file() and (stat.st_size, stat.st_mtime_ns) == (
        int(attrs.get("source_bag_size", -1)),
        int(attrs.get("source_bag_mtime_ns", -1)),
    ):
        return None
    if bag_sha256(bag_path) != attrs.get("source_bag_sha256"):
        return f"the source bag {bag_path} changed (sha256 differs)"
    return None


# --------------------------------------------------------------------------- writing


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _jsonable(dataclasses.asdict(value))
    if isinstance(value, float) and not np.isfinite(value):
        return repr(value)
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def _dump(value: Any) -> str:
    return json.dumps(_jsonable(value), sort_keys=True)


def _write_array(group: h5py.Group, name: str, value: Any) -> None:
    array = np.asarray(value)
    if name in group:
        raise CacheError(f"internal: dataset {group.name}/{name} written twice")
    group.create_dataset(name, data=array)


def _write_dataclass(group: h5py.Group, obj: Any) -> None:
    """Arrays as datasets, scalars and strings as attributes, None listed in ``none_fields``."""
    none_fields: list[str] = []
    json_fields: list[str] = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None:
            none_fields.append(f.name)
        elif isinstance(value, np.ndarray):
            _write_array(group, f.name, value)
        elif isinstance(value, (bool, int, float, str, np.generic)):
            group.attrs[f.name] = value
        else:
            group.attrs[f.name] = _dump(value)
            json_fields.append(f.name)
    group.attrs["none_fields"] = json.dumps(none_fields)
    group.attrs["json_fields"] = json.dumps(json_fields)


def _imu_moments(t_count: int, acc: np.ndarray, gyro: np.ndarray, gt: GroundTruth) -> Moments:
    """Moments of [acc, gyro] over the samples covered by valid windows."""
    edges = np.zeros(t_count + 1, dtype=np.int64)
    valid = np.asarray(gt.valid, dtype=bool)
    np.add.at(edges, np.asarray(gt.windows.start)[valid], 1)
    np.add.at(edges, np.asarray(gt.windows.stop)[valid] + 1, -1)
    covered = np.cumsum(edges[:-1]) > 0
    return Moments.of(np.hstack([acc, gyro])[covered])


def _write_moments(group: h5py.Group, moments: Mapping[str, Moments]) -> None:
    for name, m in moments.items():
        sub = group.create_group(name)
        sub.attrs["count"] = m.count
        sub.create_dataset("mean", data=m.mean)
        sub.create_dataset("m2", data=m.m2)


def _crash_hook() -> None:
    mode = os.environ.get(CRASH_HOOK_ENV, "")
    if mode == "exit":
        os._exit(86)
    if mode == "kill":
        os.kill(os.getpid(), signal.SIGKILL)


def _write_raw_imu(group: h5py.Group, imu: Any) -> None:
    raw = group.create_group("raw")
    for name in ("t", "t_record", "acc", "gyro", "valid"):
        _write_array(raw, name, getattr(imu, name))
    if getattr(imu, "q_wxyz", None) is not None:
        _write_array(raw, "q_wxyz", imu.q_wxyz)
    raw.attrs["report_json"] = _dump(getattr(imu, "report", {}))


def _write_imu(group: h5py.Group, imu: Any, gt: GroundTruth) -> None:
    group.attrs["topic"] = imu.topic
    group.attrs["acc_unit_detected"] = imu.acc_unit_detected
    group.attrs["report_json"] = _dump(gt.report)
    group.attrs["config_json"] = _dump(gt.config.to_dict())
    _write_raw_imu(group, imu)
    for name in ("t", "acc", "gyro", "imu_valid"):
        _write_array(group, name, getattr(gt, name))
    _write_dataclass(group.create_group("track"), gt.track)
    windows = group.create_group("windows")
    for name in ("start", "stop", "t0", "t1"):
        _write_array(windows, name, getattr(gt.windows, name))
    _write_dataclass(windows.create_group("biases"), gt.biases)
    _write_dataclass(windows.create_group("preint"), gt.preint)
    for name in (
        "alpha_gt",
        "beta_gt",
        "gamma_gt_wxyz",
        "bias_acc_denoised",
        "bias_gyro_denoised",
        "valid",
    ):
        _write_array(windows, name, getattr(gt, name))
    _write_dataclass(group.create_group("calibration"), gt.calibration)
    valid = np.asarray(gt.valid, dtype=bool)
    labels = {
        "bias_window": np.hstack([gt.biases.bias_acc, gt.biases.bias_gyro])[valid],
        "bias_denoised": np.hstack([gt.bias_acc_denoised, gt.bias_gyro_denoised])[valid],
    }
    moments = {"imu": _imu_moments(len(gt.t), gt.acc, gt.gyro, gt)}
    moments.update({name: Moments.of(x) for name, x in labels.items()})
    _write_moments(group.create_group("moments"), moments)


def _write_vicon(group: h5py.Group, vicon: Any) -> None:
    group.attrs["topic"] = vicon.topic
    group.attrs["msg_type"] = getattr(vicon, "msg_type", "")
    group.attrs["report_json"] = _dump(getattr(vicon, "report", {}))
    for name in ("t", "t_record", "p", "q_wxyz", "valid"):
        _write_array(group, name, getattr(vicon, name))


@dataclass(frozen=True)
class _Source:
    """What a conversion is built from: the bag and the settings."""

    bag_path: Path
    sequence_id: str
    imu_topics: dict[str, str]
    vicon_topic: str
    config: GroundTruthConfig
    calibration: dict[str, Any] | None
    acc_units: dict[str, str]

    @property
    def topics_json(self) -> str:
        return _topics_json(self.imu_topics, self.vicon_topic, self.acc_units)

    @property
    def calibration_digest(self) -> str:
        return _calibration_digest(self.calibration)


def _root_attrs(source: _Source, sha: str) -> dict[str, Any]:
    stat = source.bag_path.stat()
    return {
        "schema_version": SCHEMA_VERSION,
        "package_version": __version__,
        "sequence_id": source.sequence_id,
        "source_bag_name": source.bag_path.name,
        "source_bag_path": str(source.bag_path.resolve()),
        "source_bag_sha256": sha,
        "source_bag_size": stat.st_size,
        "source_bag_mtime_ns": stat.st_mtime_ns,
        "config_json": _dump(source.config.to_dict()),
        "config_fingerprint": source.config.fingerprint(),
        "topics_json": source.topics_json,
        "calibration_digest": source.calibration_digest,
        "cache_key": cache_key(
            sha,
            source.config,
            imu_topics=source.imu_topics,
            vicon_topic=source.vicon_topic,
            calibration=source.calibration,
            acc_units=source.acc_units,
        ),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "build_id": uuid.uuid4().hex,
    }


def _compute(source: _Source) -> tuple[Any, dict[str, GroundTruth]]:
    from helmetposer_data.bag import read_sequence

    recorded = read_sequence(
        source.bag_path, source.imu_topics, source.vicon_topic, acc_units=source.acc_units
    )
    truths = {}
    for name in source.imu_topics:
        given = (source.calibration or {}).get(name)
        imu = recorded.imus[name]
        truths[name] = compute_ground_truth(imu, recorded.vicon, source.config, calibration=given)
    return recorded, truths


def _write_file(tmp: Path, source: _Source, sha: str, recorded: Any, truths: dict) -> None:
    with h5py.File(tmp, "w") as h5:
        for key, value in _root_attrs(source, sha).items():
            h5.attrs[key] = value
        _write_vicon(h5.create_group("vicon"), recorded.vicon)
        imus = h5.create_group("imu")
        for i, (name, gt) in enumerate(truths.items()):
            _write_imu(imus.create_group(name), recorded.imus[name], gt)
            if i == 0:
                h5.flush()
                _crash_hook()
        h5.attrs["complete"] = True
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())


def _temp_files(out_path: Path) -> list[Path]:
    return sorted(out_path.parent.glob(f".{out_path.name}.tmp-*"))


def _remove_stale_temps(out_path: Path) -> None:
    """Delete temporary files left by a crashed writer (call only while holding the lock)."""
    for tmp in _temp_files(out_path):
        logger.warning("removing stale temporary file %s (a conversion was interrupted)", tmp)
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def _locked(out_path: Path) -> Iterator[None]:
    lock = FileLock(str(out_path) + ".lock")
    try:
        lock.acquire(timeout=_LOCK_NOTICE_S)
    except Timeout:
        logger.info("waiting for another process converting %s (lock %s)", out_path, lock.lock_file)
        lock.acquire()
    try:
        yield
    finally:
        lock.release()


def _fsync_dir(directory: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _build(source: _Source, out_path: Path) -> None:
    sha = bag_sha256(source.bag_path)
    logger.info("converting %s -> %s", source.bag_path, out_path)
    recorded, truths = _compute(source)
    tmp = out_path.with_name(f".{out_path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        _write_file(tmp, source, sha, recorded, truths)
        os.replace(tmp, out_path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(out_path.parent)


def _default_sequence_id(bag_path: Path) -> str:
    try:
        return registry.parse_sequence(bag_path.stem).id
    except registry.RegistryError:
        return bag_path.stem


def convert_bag(
    bag_path: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    *,
    sequence_id: str | None = None,
    imu_topics: Mapping[str, str] | None = None,
    vicon_topic: str = DEFAULT_VICON_TOPIC,
    config: GroundTruthConfig | None = None,
    calibration: Mapping[str, Any] | None = None,
    acc_units: Mapping[str, str] | None = None,
    force: bool = False,
) -> Path:
    """Convert a bag into an HDF5 cache (or keep the existing one when its key matches).

    The bag is read in one pass; the ground truth is computed per IMU; the file is written
    to a temporary name in the destination directory and renamed. A lock file
    (``<out_path>.lock``) makes concurrent callers wait for one conversion.

    Args:
        bag_path: ROS1 or ROS2 bag.
        out_path: Destination ``.h5`` file.
        sequence_id: Id stored in the file; default: the bag's stem (canonical when it is a
            HelmetPoser id such as ``a_w``).
        imu_topics: IMU name -> topic; default ``{"livox": "/livox/imu", "vectornav":
            "/vectorNAV/IMU"}``. Use your own names and topics for your own recording.
        vicon_topic: Helmet pose topic (PoseStamped or TransformStamped).
        config: Ground-truth settings (default :class:`GroundTruthConfig`).
        calibration: IMU name -> a given :class:`~helmetposer_data.calibration.Calibration`
            instead of estimating it.
        acc_units: IMU name -> ``"g"``, ``"m/s^2"`` or ``"auto"``: the unit of
            ``linear_acceleration`` in the bag. Default: the registry's unit for the
            HelmetPoser IMUs on their own topics, detection for any other.
        force: Rebuild even when the existing file is up to date.

    Returns:
        ``out_path`` as a :class:`~pathlib.Path`.

    Raises:
        CacheError: The bag does not exist, ``out_path`` is the bag itself, or no IMU
            topic was given.
        helmetposer_data.bag.BagError: The bag or a topic cannot be read.
        ValueError: Ground truth cannot be computed (calibration, interpolation errors).
    """
    bag = Path(bag_path).expanduser()
    out = Path(out_path).expanduser()
    if not bag.exists():
        raise CacheError(f"{bag}: no such bag file; check the path (or download the sequence)")
    if out.exists() and out.samefile(bag):
        raise CacheError(
            f"{out}: the output is the bag itself and would overwrite it; "
            f"give another path, e.g. {bag.with_suffix('.h5')}"
        )
    topics = dict(DEFAULT_IMU_TOPICS if imu_topics is None else imu_topics)
    if not topics:
        raise CacheError(f"{bag}: no IMU topic given; pass imu_topics={{'name': '/topic'}}")
    source = _Source(
        bag,
        sequence_id or _default_sequence_id(bag),
        topics,
        vicon_topic,
        config or GroundTruthConfig(),
        dict(calibration) if calibration else None,
        resolve_acc_units(topics, acc_units),
    )

    def fresh() -> bool:
        reason = stale_reason(
            out,
            bag_path=bag,
            config=source.config,
            imu_topics=topics,
            vicon_topic=vicon_topic,
            calibration=source.calibration or {},
            acc_units=source.acc_units,
        )
        if reason and out.exists():
            logger.info("rebuilding %s: %s", out, reason)
        return reason is None

    if not force and fresh():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with _locked(out):
        _remove_stale_temps(out)
        if force or not fresh():
            _build(source, out)
    return out


# --------------------------------------------------------------------------- reading


def _from_h5_attr(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _read_dataclass(group: h5py.Group, cls: type) -> Any:
    none_fields = set(json.loads(group.attrs.get("none_fields", "[]")))
    json_fields = set(json.loads(group.attrs.get("json_fields", "[]")))
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name in group:
            kwargs[f.name] = group[f.name][()]
        elif f.name in group.attrs:
            value = _from_h5_attr(group.attrs[f.name])
            kwargs[f.name] = json.loads(value) if f.name in json_fields else value
        elif f.name in none_fields:
            kwargs[f.name] = None
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise CacheError(
                f"{group.file.filename}: {group.name} lacks field {f.name!r} of {cls.__name__}; "
                "the file predates this package version: rebuild it with --force"
            )
    return cls(**kwargs)


def _read_moments(group: h5py.Group) -> dict[str, Moments]:
    return {
        name: Moments(int(sub.attrs["count"]), sub["mean"][()], sub["m2"][()])
        for name, sub in group.items()
    }


def _read_imu(group: h5py.Group, name: str) -> PreparedImu:
    from helmetposer_data.biases import WindowBiases
    from helmetposer_data.calibration import Calibration
    from helmetposer_data.interpolation import PoseTrack
    from helmetposer_data.preintegration import Preintegrated, Windows

    windows = group["windows"]
    raw = group["raw"]
    raw_imu = RawImu(
        topic=str(_from_h5_attr(group.attrs["topic"])),
        **{k: raw[k][()] for k in ("t", "t_record", "acc", "gyro", "valid")},
        acc_unit_detected=str(_from_h5_attr(group.attrs["acc_unit_detected"])),
        report=json.loads(raw.attrs["report_json"]),
    )
    return PreparedImu(
        name=name,
        topic=raw_imu.topic,
        t=group["t"][()],
        acc=group["acc"][()],
        gyro=group["gyro"][()],
        track=_read_dataclass(group["track"], PoseTrack),
        windows=Windows(**{k: windows[k][()] for k in ("start", "stop", "t0", "t1")}),
        preint=_read_dataclass(windows["preint"], Preintegrated),
        alpha_gt=windows["alpha_gt"][()],
        beta_gt=windows["beta_gt"][()],
        gamma_gt_wxyz=windows["gamma_gt_wxyz"][()],
        biases=_read_dataclass(windows["biases"], WindowBiases),
        bias_acc_denoised=windows["bias_acc_denoised"][()],
        bias_gyro_denoised=windows["bias_gyro_denoised"][()],
        valid=windows["valid"][()].astype(bool),
        imu_valid=group["imu_valid"][()].astype(bool),
        calibration=_read_dataclass(group["calibration"], Calibration),
        config=_config_from_json(group.attrs["config_json"]),
        acc_unit_detected=raw_imu.acc_unit_detected,
        report=json.loads(group.attrs["report_json"]),
        raw=raw_imu,
        moments=_read_moments(group["moments"]),
    )


def _unreadable_error(path: Path, exc: OSError) -> CacheError:
    """The error for a file h5py cannot open; a ROS bag given by mistake gets its own hint."""
    try:
        with open(path, "rb") as handle:
            is_bag = handle.read(13).startswith(b"#ROSBAG")
    except OSError:
        is_bag = False
    if is_bag:
        return CacheError(
            f"{path}: this is a ROS bag, not a prepared HDF5 cache; convert it first with "
            f"`python -m helmetposer_data.prepare --bag {path} --out OUT.h5` (or convert_bag) "
            "and open OUT.h5"
        )
    return CacheError(
        f"{path}: not a readable HDF5 cache ({exc}); delete it and run the conversion again"
    )


def _missing_file_error(path: Path) -> CacheError:
    return CacheError(
        f"{path}: no such cache file; create it with "
        f"`python -m helmetposer_data.prepare --bag BAG --out {path}`"
    )


@contextlib.contextmanager
def _open_checked(
    path: Path, config: GroundTruthConfig | None = None, sha: str | None = None
) -> Iterator[tuple[h5py.File, dict[str, Any]]]:
    """Open a cache for reading after checking its key; yields the file and its attributes."""
    if not path.is_file():
        raise _missing_file_error(path)
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise _unreadable_error(path, exc) from None
    with h5:
        attrs = {k: _from_h5_attr(v) for k, v in h5.attrs.items()}
        reason = _key_mismatch(attrs, config=config, topics_json=None, calibration_digest=None)
        if reason is None and sha is not None and attrs.get("source_bag_sha256") != sha:
            reason = "it was built from another bag (sha256 differs)"
        if reason:
            raise CacheError(f"{path}: cache key mismatch: {reason}; {_rebuild_hint(path, attrs)}")
        yield h5, attrs


def _imu_group(h5: h5py.File, path: Path, imu: str) -> h5py.Group:
    if imu not in h5["imu"]:
        raise CacheError(f"{path}: no IMU {imu!r}; the file has {sorted(h5['imu'])}")
    return h5["imu"][imu]


def open_sequence(
    path: str | os.PathLike[str],
    *,
    config: GroundTruthConfig | None = None,
    bag_sha256: str | None = None,
) -> PreparedSequence:
    """Read a prepared sequence written by :func:`convert_bag`.

    Args:
        path: The HDF5 cache.
        config: When given, the file must have been built with these settings.
        bag_sha256: When given, the file must have been built from this bag.

    Returns:
        The sequence with every array as numpy.

    Raises:
        CacheError: The file is missing, unreadable, incomplete, or its key (schema or
            package version, settings, bag) does not match; the message says how to rebuild.
    """
    path = Path(path).expanduser()
    with _open_checked(path, config, bag_sha256) as (h5, attrs):
        try:
            imus = {name: _read_imu(group, name) for name, group in h5["imu"].items()}
            vicon = h5["vicon"]
            vicon_raw = ViconRaw(vicon["t"][()], vicon["p"][()], vicon["q_wxyz"][()])
            vicon_valid = vicon["valid"][()].astype(bool)
        except KeyError as exc:  # a layout this version does not know: never half-read it
            raise CacheError(
                f"{path}: the file lacks {exc} (written by another layout); rebuild it with "
                f"`python -m helmetposer_data.prepare --bag BAG --out {path} --force`"
            ) from None
    return PreparedSequence(
        id=str(attrs["sequence_id"]),
        path=path,
        attrs=attrs,
        imus=imus,
        vicon=vicon_raw,
        vicon_valid=vicon_valid,
    )


def read_arrays(
    path: str | os.PathLike[str], imu: str, names: tuple[str, ...]
) -> dict[str, np.ndarray]:
    """Read only some datasets of one IMU (paths relative to ``/imu/<imu>``), key-checked.

    Used by the dataset to load a file quickly, e.g. ``("acc", "gyro", "windows/stop")``.

    Raises:
        CacheError: Unreadable or stale file, or no such IMU / dataset.
    """
    path = Path(path)
    with _open_checked(path) as (h5, _):
        group = _imu_group(h5, path, imu)
        try:
            return {name: group[name][()] for name in names}
        except KeyError as exc:
            raise CacheError(f"{path}: /imu/{imu} lacks {exc}; rebuild it with --force") from None


def read_moments(path: str | os.PathLike[str], imu: str) -> dict[str, Moments]:
    """The normalisation moments stored for one IMU (see :class:`PreparedImu`)."""
    path = Path(path)
    with _open_checked(path) as (h5, _):
        return _read_moments(_imu_group(h5, path, imu)["moments"])
