"""Building a prepared file: read the bag once, compute the ground truth, write atomically.

Safety rules:

- The file is written under a temporary name beside the destination and renamed into
  place (:func:`helmetposer_data.atomic.atomic_target`), so a reader never sees a partial
  file and a crash leaves at most a temporary file, which the next conversion removes.
- Concurrent conversions of one bag are serialised by ``fcntl.flock`` on the bag itself,
  opened read-only (a ROS2 bag directory is locked the same way): a second process waits,
  then finds the finished file and keeps it. Nothing is left behind: no lock file. Where
  ``flock`` is unsupported (some network file systems, Windows) conversions run without
  the lock; the atomic rename still guarantees one complete, correct file.
- A file whose key (:mod:`~.key`) does not match is rebuilt; an up-to-date one is kept.

What ``prepare`` gives a conversion from the *other* recordings of a dataset (the helmet's
calibration for a recording whose own failed or is weak, the device's intrinsics for
corrected labels, and the recording's own calibration from prepare's survey:
:class:`DerivedInputs`) is part of the key: the file records the digest of what it used
(root attribute ``derived_digest``: the calibration, intrinsics, and which recordings'
bags they come from) and its provenance (``derived_json`` per IMU). A file whose inputs
differ from those asked for is rebuilt, so a prepared file depends only on its bag, the
settings and these inputs, never on the order in which a dataset was prepared.

The ground-truth pipeline (scipy) is imported only here, and only when a file is built.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import logging
import os
import signal
import uuid
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from helmetposer_data import atomic, registry
from helmetposer_data._version import __version__
from helmetposer_data.cache.key import (
    DEFAULT_IMU_TOPICS,
    DEFAULT_VICON_TOPIC,
    bag_sha256,
    cache_key,
    calibration_digest,
    derived_digest,
    resolve_acc_units,
    stale_reason,
    topics_json,
)
from helmetposer_data.cache.model import AttrValue, CacheError
from helmetposer_data.cache.schema import SCHEMA_VERSION, dump_json, write_prepared
from helmetposer_data.config import GroundTruthConfig

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no flock, the atomic rename still holds
    fcntl = None  # type: ignore[assignment]

if TYPE_CHECKING:  # annotations only: importing them would pull in scipy
    from helmetposer_data.bag import RecordedSequence
    from helmetposer_data.groundtruth import GroundTruth, HelmetCalibration, SurveyedRecording
    from helmetposer_data.groundtruth.calibration import Calibration
    from helmetposer_data.groundtruth.intrinsics import DeviceIntrinsics, RecordingIntrinsics

__all__ = [
    "CRASH_HOOK_ENV",
    "DerivedInputs",
    "GravityWarning",
    "ReadBag",
    "convert_bag",
    "gravity_note",
]

logger = logging.getLogger(__name__)

#: Test hook: ``exit`` or ``kill`` makes the writer die right after the first IMU group is
#: written into the temporary file (``os._exit`` / SIGKILL), to prove crash safety.
CRASH_HOOK_ENV = "HELMETPOSER_CACHE_TEST_CRASH"


class GravityWarning(UserWarning):
    """A recording that is not HelmetPoser's got the HelmetPoser lab's gravity by default."""


def gravity_note(
    sequence_id: str, imu_topics: Mapping[str, str], settings: GroundTruthConfig
) -> str:
    """What to tell about the gravity of a conversion ("" when nothing needs saying).

    A HelmetPoser recording (a registry id on the HelmetPoser topics) is labelled with the
    recording lab's gravity, :data:`~helmetposer_data.registry.DEFAULT_GRAVITY`. Any other
    bag that gets that same value was most likely not given its own: the labels carry
    ``(g_true - g_used)`` along the vertical, so say which gravity was used and how to set it.
    """
    helmetposer = sequence_id in registry.SEQUENCES and all(
        DEFAULT_IMU_TOPICS.get(name) == topic for name, topic in imu_topics.items()
    )
    if helmetposer or settings.gravity != registry.DEFAULT_GRAVITY:
        return ""
    return (
        f"gravity {settings.gravity} m/s^2 used for {sequence_id}: the HelmetPoser lab's "
        "default, not your site's; the labels carry the difference along the vertical. Set "
        "yours with --gravity G (prepare) or GroundTruthConfig(gravity=G)"
    )


@dataclass(frozen=True)
class DerivedInputs:
    """What prepare gives one IMU's ground truth from the dataset's recordings (in the key).

    Attributes:
        calibration: The calibration to use: the recording's own from prepare's first pass
            (a ``Calibration``; the same the conversion would estimate) or the helmet's (a
            ``HelmetCalibration`` or a ``Calibration`` with the helmet's rotation and lever
            arm); None: estimate it.
        calibration_source: ``estimated`` (the recording's own) or ``dataset`` (the helmet's).
        intrinsics: The recording's own intrinsics from the first pass (None: estimate them).
        device: The device's intrinsics for corrected labels (None: the recording's own).
        notes: What was done and why, for the summary.
        recordings: The recordings whose estimates entered the inputs, as
            ``"A_w@<sha256 prefix of its bag>"`` (the recording itself for its own
            calibration; the helmet's and the device's recordings otherwise).
    """

    calibration: Calibration | HelmetCalibration | None = None
    calibration_source: str = "estimated"
    intrinsics: RecordingIntrinsics | None = None
    device: DeviceIntrinsics | None = None
    notes: tuple[str, ...] = ()
    recordings: tuple[str, ...] = ()

    @property
    def from_others(self) -> bool:
        """The inputs come from other recordings too (the helmet's or the device's values).

        False for the recording's own calibration and intrinsics: the conversion would
        estimate exactly these from the bag, so such a file is the one ``convert_bag`` builds
        alone (the same key).
        """
        return self.calibration_source != "estimated" or self.device is not None

    def key_parts(self) -> dict[str, object]:
        """What the file's labels depend on beyond its bag (empty: nothing; notes never)."""
        if not self.from_others:
            return {}
        return {
            "calibration_source": self.calibration_source,
            "calibration": self.calibration,
            "intrinsics": None if self.intrinsics is None else self.intrinsics.to_dict(),
            "device": None if self.device is None else self.device.to_dict(),
            "recordings": sorted(self.recordings),
        }

    def record(self) -> dict[str, object]:
        """The provenance written to the file (``derived_json``)."""
        device = self.device
        return {
            "calibration_source": self.calibration_source,
            "calibration_method": getattr(self.calibration, "method", ""),
            "notes": list(self.notes),
            "device_recordings": [] if device is None else list(device.recordings),
            "device": None if device is None else device.to_dict(),
            "recordings": sorted(self.recordings),
        }


@dataclass(frozen=True)
class ReadBag:
    """A bag already read and its IMUs already surveyed (prepare's single pass).

    Attributes:
        recorded: ``read_sequence`` of the bag on the conversion's topics and units.
        imus: IMU name -> its :class:`~helmetposer_data.groundtruth.SurveyedRecording` with
            the conversion's settings (the labels come from its re-timed streams).
    """

    recorded: RecordedSequence
    imus: Mapping[str, SurveyedRecording]


@dataclass(frozen=True)
class _Source:
    """What a conversion is built from: the bag and the settings."""

    bag_path: Path
    sequence_id: str
    imu_topics: dict[str, str]
    vicon_topic: str
    settings: GroundTruthConfig
    calibration: dict[str, Calibration] | None
    acc_units: dict[str, str]
    derived: dict[str, DerivedInputs]

    @property
    def derived_digest(self) -> str:
        return derived_digest({name: d.key_parts() for name, d in self.derived.items()})

    def stale_reason(self, out: Path) -> str | None:
        return stale_reason(
            out,
            bag_path=self.bag_path,
            settings=self.settings,
            imu_topics=self.imu_topics,
            vicon_topic=self.vicon_topic,
            calibration=self.calibration or {},
            acc_units=self.acc_units,
            derived=self.derived_digest,
        )


def _root_attrs(source: _Source, sha: str) -> dict[str, AttrValue]:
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
        "config_json": dump_json(source.settings.to_dict()),
        "config_fingerprint": source.settings.fingerprint(),
        "topics_json": topics_json(source.imu_topics, source.vicon_topic, source.acc_units),
        "calibration_digest": calibration_digest(source.calibration),
        "derived_digest": source.derived_digest,
        "gravity": source.settings.gravity,
        "gravity_source": "default (HelmetPoser lab)"
        if source.settings.gravity == registry.DEFAULT_GRAVITY
        else "settings",
        "cache_key": cache_key(
            sha,
            source.settings,
            imu_topics=source.imu_topics,
            vicon_topic=source.vicon_topic,
            calibration=source.calibration,
            acc_units=source.acc_units,
            derived=source.derived_digest,
        ),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "build_id": uuid.uuid4().hex,
    }


def _compute(
    source: _Source, read: ReadBag | None = None
) -> tuple[RecordedSequence, dict[str, GroundTruth]]:
    from helmetposer_data.bag import read_sequence
    from helmetposer_data.groundtruth import compute_ground_truth, vicon_front

    if read is not None:
        recorded = read.recorded
    else:
        recorded = read_sequence(
            source.bag_path,
            source.imu_topics,
            source.vicon_topic,
            acc_units=source.acc_units,  # type: ignore[arg-type]  # checked by resolve_acc_units
        )
    truths = {}
    shared = None  # the Vicon's work, once per recording (computed when an IMU needs it)
    for name in source.imu_topics:
        derived = source.derived.get(name, DerivedInputs())
        given = (source.calibration or {}).get(name) or derived.calibration
        surveyed = None if read is None else read.imus.get(name)
        if surveyed is not None:  # the same computation, the streams re-timed once
            truths[name] = surveyed.ground_truth(
                given, intrinsics=derived.intrinsics, device=derived.device
            )
            continue
        shared = shared or vicon_front(recorded.vicon, source.settings)
        truths[name] = compute_ground_truth(
            recorded.imus[name],
            recorded.vicon,
            source.settings,
            calibration=given,
            intrinsics=derived.intrinsics,
            device=derived.device,
            vicon_front=shared,
        )
    return recorded, truths


def _records(source: _Source) -> dict[str, dict[str, object]]:
    """``derived_json`` per IMU: prepare's inputs, or how the calibration was obtained."""
    out = {}
    for name in source.imu_topics:
        derived = source.derived.get(name, DerivedInputs())
        record = derived.record()
        if name in (source.calibration or {}):
            record["calibration_source"] = "given"
        out[name] = record
    return out


def _crash_hook() -> None:
    mode = os.environ.get(CRASH_HOOK_ENV, "")
    if mode == "exit":
        os._exit(86)
    if mode == "kill":
        os.kill(os.getpid(), signal.SIGKILL)


def _build(source: _Source, out: Path, read: ReadBag | None = None) -> None:
    logger.info("converting %s -> %s", source.bag_path, out)
    note = gravity_note(source.sequence_id, source.imu_topics, source.settings)
    if note:
        logger.warning("%s", note)
        warnings.warn(note, GravityWarning, stacklevel=4)
    sha = bag_sha256(source.bag_path)  # once per bag version and process (it is remembered)
    recorded, truths = _compute(source, read)
    with atomic.atomic_target(out) as tmp:
        write_prepared(
            tmp,
            _root_attrs(source, sha),
            recorded,
            truths,
            after_first_imu=_crash_hook,
            derived=_records(source),
        )


def _temp_files(out: Path) -> list[Path]:
    return sorted(out.parent.glob(f".{out.name}.*{atomic.TEMP_MARK}"))


def _remove_stale_temps(out: Path) -> None:
    """Delete temporary files of a crashed writer (only while holding the bag's lock)."""
    for tmp in _temp_files(out):
        logger.warning("removing stale temporary file %s (a conversion was interrupted)", tmp)
        tmp.unlink(missing_ok=True)


def _acquire(fd: int, bag: Path) -> bool:
    """Exclusive flock on ``fd`` (waiting for another converter); False if unsupported."""
    if fcntl is None:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        logger.info("waiting for another process converting %s", bag)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        return True
    except OSError:
        return False


@contextlib.contextmanager
def _bag_lock(bag: Path) -> Iterator[bool]:
    """Hold an exclusive flock on the bag (file or ROS2 directory); yields whether it is held.

    Closing the descriptor releases the lock, also when the process dies.
    """
    try:
        fd = os.open(bag, os.O_RDONLY)
    except OSError:
        yield False
        return
    try:
        yield _acquire(fd, bag)
    finally:
        os.close(fd)


def convert_bag(
    bag_path: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    *,
    sequence_id: str | None = None,
    imu_topics: Mapping[str, str] | None = None,
    vicon_topic: str = DEFAULT_VICON_TOPIC,
    settings: GroundTruthConfig | None = None,
    calibration: Mapping[str, Calibration] | None = None,
    acc_units: Mapping[str, str] | None = None,
    force: bool = False,
    derived: Mapping[str, DerivedInputs] | None = None,
    read: ReadBag | None = None,
) -> Path:
    """Convert a bag into a prepared HDF5 file (or keep the existing one when its key matches).

    The bag is read in one pass; the ground truth is computed per IMU; the file is written
    to a temporary name beside ``out_path`` and renamed. Concurrent callers converting the
    same bag wait for one conversion (``flock`` on the bag; no lock file is created).

    Args:
        bag_path: ROS1 bag file or ROS2 bag directory.
        out_path: Destination ``.h5`` file.
        sequence_id: Id stored in the file; default: the id the bag's name names
            (:func:`helmetposer_data.registry.sequence_id_for_path`), else its stem.
        imu_topics: IMU name -> topic; default ``{"livox": "/livox/imu", "vectornav":
            "/vectorNAV/IMU"}``. Use your own names and topics for your own recording.
        vicon_topic: Helmet pose topic (PoseStamped or TransformStamped).
        settings: Ground-truth settings (default :class:`GroundTruthConfig`).
        calibration: IMU name -> a given ``helmetposer_data.groundtruth.calibration.Calibration``
            instead of estimating it.
        acc_units: IMU name -> ``"g"``, ``"m/s^2"`` or ``"auto"``: the unit of
            ``linear_acceleration`` in the bag. Default: the registry's unit for the
            HelmetPoser IMUs on their own topics, detection for any other.
        force: Rebuild even when the existing file is up to date.
        derived: IMU name -> what ``prepare`` gives it from the dataset's recordings
            (:class:`DerivedInputs`; part of the key: a file built with other inputs is
            rebuilt).
        read: The bag already read on these topics and units and its IMUs surveyed with
            these settings (prepare's single pass; :class:`ReadBag`): not read again. The
            file is the one built without it.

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
        sequence_id or registry.sequence_id_for_path(bag),
        topics,
        vicon_topic,
        settings or GroundTruthConfig(),
        dict(calibration) if calibration else None,
        resolve_acc_units(topics, acc_units),
        dict(derived or {}),
    )
    if not force and source.stale_reason(out) is None:
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with _bag_lock(bag) as locked:
        if locked:
            _remove_stale_temps(out)
        reason = None if force else source.stale_reason(out)
        if force or reason is not None:
            if reason is not None and out.exists():
                logger.info("rebuilding %s: %s", out, reason)
            _build(source, out, read)
    return out
