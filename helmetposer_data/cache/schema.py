"""The HDF5 layout of a prepared file (docs/SCHEMA.md): writing it, and decoding its groups.

Writing takes the ground truth computed by the pipeline; decoding returns the typed records of
:mod:`helmetposer_data.cache.model`. This module imports neither scipy nor the ground-truth
pipeline (its types appear only in annotations), so reading a prepared file stays light.
Key checks (versions, settings, bag) are :mod:`helmetposer_data.cache.key`'s; the checked,
public readers are :mod:`helmetposer_data.cache.read`'s.

Layout in brief (every dataset, unit and attribute: docs/SCHEMA.md)::

    /                attrs: schema_version, package_version, sequence_id, source_bag_*,
                     config_json, config_fingerprint, topics_json, calibration_digest,
                     derived_digest, gravity, gravity_source, cache_key, created, build_id,
                     complete (written last)
    /vicon           t, t_record, p, q_wxyz, valid
    /imu/<name>      t, acc, gyro, imu_valid; raw/; track/; windows/ (+ biases/, preint/,
                     corrected/ with corrected_labels=True); calibration/; moments/ (imu,
                     bias_window, bias_denoised[, bias_corrected, bias_corrected_denoised]);
                     extra/; attrs report_json, config_json, derived_json
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import h5py
import numpy as np

from helmetposer_data.cache.model import (
    AttrValue,
    CacheError,
    Moments,
    PreparedImu,
    RawImu,
    ViconRaw,
)
from helmetposer_data.config import settings_from_json
from helmetposer_data.groundtruth.biases import WindowBiases
from helmetposer_data.groundtruth.preintegration import Preintegrated, Windows
from helmetposer_data.groundtruth.records import Calibration, CorrectedLabels, ImuLabels, PoseTrack

if TYPE_CHECKING:  # annotations only: importing them would pull in scipy
    from helmetposer_data.bag import ImuSamples, RecordedSequence, ViconPoses
    from helmetposer_data.groundtruth import GroundTruth

__all__ = [
    "SCHEMA_VERSION",
    "decode_attrs",
    "open_file",
    "read_derived",
    "read_imu_group",
    "read_moments_group",
    "read_vicon_group",
    "write_prepared",
]

#: Version of the file layout in docs/SCHEMA.md; bump on any change to it.
#: 2: settings slots, full co-moment matrices in ``moments/*/m2``, ``extra/`` groups.
#: 3: ``windows/corrected/`` (corrected labels), ``derived_json`` (prepare's dataset inputs).
#: 4: root ``derived_digest`` (prepare's dataset inputs in the key), ``gravity``,
#: ``gravity_source``; ``derived_json`` gains ``recordings``.
SCHEMA_VERSION = 4

#: Top-level ``GroundTruth`` fields with a place of their own in the layout; any other
#: field a newer pipeline adds is kept under ``imu/<name>/extra``.
_GT_FIELDS = frozenset(
    {f.name for f in dataclasses.fields(ImuLabels)}
    | {"report", "intrinsics", "corrected"}  # intrinsics: stored in report["intrinsics"]
)
_WINDOW_ARRAYS = (
    "alpha_gt",
    "beta_gt",
    "gamma_gt_wxyz",
    "bias_acc_denoised",
    "bias_gyro_denoised",
    "valid",
)
_BOOKKEEPING = frozenset({"none_fields", "json_fields"})

_R = TypeVar("_R")


# --------------------------------------------------------------------------- JSON helpers


def _jsonable(value: object) -> object:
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


def dump_json(value: object) -> str:
    """Key-sorted JSON of ``value`` (arrays, numpy scalars and dataclasses made plain)."""
    return json.dumps(_jsonable(value), sort_keys=True)


def _json_object(text: AttrValue) -> dict[str, object]:
    value = json.loads(str(text))
    return dict(value) if isinstance(value, Mapping) else {}


# --------------------------------------------------------------------------- writing


def _write_array(group: h5py.Group, name: str, value: object) -> None:
    if name in group:
        raise CacheError(f"internal: dataset {group.name}/{name} written twice")
    group.create_dataset(name, data=np.asarray(value))


def _write_fields(group: h5py.Group, values: Mapping[str, object]) -> None:
    """Arrays as datasets, scalars and strings as attributes, None listed in ``none_fields``."""
    none_fields: list[str] = []
    json_fields: list[str] = []
    for name, value in values.items():
        if value is None:
            none_fields.append(name)
        elif isinstance(value, np.ndarray):
            _write_array(group, name, value)
        elif isinstance(value, (bool, int, float, str, np.generic)):
            group.attrs[name] = value
        else:
            group.attrs[name] = dump_json(value)
            json_fields.append(name)
    group.attrs["none_fields"] = json.dumps(none_fields)
    group.attrs["json_fields"] = json.dumps(json_fields)


def _fields_of(obj: object, skip: frozenset[str] = frozenset()) -> dict[str, object]:
    if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        raise CacheError(f"internal: {type(obj).__name__} is not a dataclass instance")
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.name not in skip}


def _covered_samples(n_samples: int, start: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """(N,) True for the samples inside at least one of the windows ``start..stop``."""
    edges = np.zeros(n_samples + 1, dtype=np.int64)
    np.add.at(edges, start, 1)
    np.add.at(edges, stop + 1, -1)
    return np.cumsum(edges[:-1]) > 0


def _imu_moments(gt: GroundTruth) -> dict[str, Moments]:
    valid = np.asarray(gt.valid, dtype=bool)
    start = np.asarray(gt.windows.start)[valid]
    stop = np.asarray(gt.windows.stop)[valid]
    covered = _covered_samples(len(gt.t), start, stop)
    moments = {
        "imu": Moments.of(np.hstack([gt.acc, gt.gyro])[covered]),
        "bias_window": Moments.of(np.hstack([gt.biases.bias_acc, gt.biases.bias_gyro])[valid]),
        "bias_denoised": Moments.of(
            np.hstack([gt.bias_acc_denoised, gt.bias_gyro_denoised])[valid]
        ),
    }
    c = gt.corrected
    if c is not None:
        moments["bias_corrected"] = Moments.of(
            np.hstack([c.biases.bias_acc, c.biases.bias_gyro])[valid]
        )
        moments["bias_corrected_denoised"] = Moments.of(
            np.hstack([c.bias_acc_denoised, c.bias_gyro_denoised])[valid]
        )
    return moments


def _write_moments(group: h5py.Group, moments: Mapping[str, Moments]) -> None:
    for name, m in moments.items():
        sub = group.create_group(name)
        sub.attrs["count"] = m.count
        sub.create_dataset("mean", data=m.mean)
        sub.create_dataset("m2", data=m.m2)


def _write_raw_imu(group: h5py.Group, imu: ImuSamples) -> None:
    raw = group.create_group("raw")
    for name in ("t", "t_record", "acc", "gyro", "valid"):
        _write_array(raw, name, getattr(imu, name))
    if imu.q_wxyz is not None:
        _write_array(raw, "q_wxyz", imu.q_wxyz)
    raw.attrs["report_json"] = dump_json(imu.report)


def _write_corrected(windows: h5py.Group, gt: GroundTruth) -> None:
    """``windows/corrected/``: the labels of the intrinsics-corrected measurements."""
    c = gt.corrected
    if c is None:
        return
    group = windows.create_group("corrected")
    _write_fields(group.create_group("biases"), _fields_of(c.biases))
    for name in ("bias_acc_denoised", "bias_gyro_denoised", "E_acc", "E_gyro"):
        _write_array(group, name, getattr(c, name))
    group.attrs["source_json"] = dump_json(c.source)


def _write_imu(
    group: h5py.Group, imu: ImuSamples, gt: GroundTruth, derived: Mapping[str, object]
) -> None:
    group.attrs["topic"] = imu.topic
    group.attrs["acc_unit_detected"] = imu.acc_unit_detected
    group.attrs["report_json"] = dump_json(gt.report)
    group.attrs["config_json"] = dump_json(gt.config.to_dict())
    group.attrs["derived_json"] = dump_json(derived)
    _write_raw_imu(group, imu)
    for name in ("t", "acc", "gyro", "imu_valid"):
        _write_array(group, name, getattr(gt, name))
    _write_fields(group.create_group("track"), _fields_of(gt.track))
    windows = group.create_group("windows")
    for name in ("start", "stop", "t0", "t1"):
        _write_array(windows, name, getattr(gt.windows, name))
    _write_fields(windows.create_group("biases"), _fields_of(gt.biases))
    _write_fields(windows.create_group("preint"), _fields_of(gt.preint))
    for name in _WINDOW_ARRAYS:
        _write_array(windows, name, getattr(gt, name))
    _write_corrected(windows, gt)
    _write_fields(group.create_group("calibration"), _fields_of(gt.calibration))
    _write_moments(group.create_group("moments"), _imu_moments(gt))
    _write_fields(group.create_group("extra"), _fields_of(gt, skip=_GT_FIELDS))


def _write_vicon(group: h5py.Group, vicon: ViconPoses) -> None:
    group.attrs["topic"] = vicon.topic
    group.attrs["msg_type"] = vicon.msg_type
    group.attrs["report_json"] = dump_json(vicon.report)
    for name in ("t", "t_record", "p", "q_wxyz", "valid"):
        _write_array(group, name, getattr(vicon, name))


def write_prepared(
    path: Path,
    attrs: Mapping[str, AttrValue],
    recorded: RecordedSequence,
    truths: Mapping[str, GroundTruth],
    *,
    after_first_imu: Callable[[], None] | None = None,
    derived: Mapping[str, Mapping[str, object]] | None = None,
) -> None:
    """Write one prepared file at ``path`` (a temporary name: the caller renames it).

    Args:
        path: File to create.
        attrs: Root attributes (the cache key and provenance, :mod:`~.key`).
        recorded: The bag as read (raw IMU samples and Vicon poses).
        truths: IMU name -> its ground truth.
        after_first_imu: Called once the first IMU group is flushed (crash-safety tests).
        derived: IMU name -> what prepare gave it from other recordings (provenance, JSON).
    """
    with h5py.File(path, "w") as h5:
        for key, value in attrs.items():
            h5.attrs[key] = value
        _write_vicon(h5.create_group("vicon"), recorded.vicon)
        imus = h5.create_group("imu")
        for i, (name, gt) in enumerate(truths.items()):
            _write_imu(
                imus.create_group(name), recorded.imus[name], gt, (derived or {}).get(name, {})
            )
            if i == 0 and after_first_imu is not None:
                h5.flush()
                after_first_imu()
        h5.attrs["complete"] = True


# --------------------------------------------------------------------------- decoding


def _decode(value: object) -> AttrValue:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        item = value.item()
        return item if isinstance(item, (str, int, float, bool)) else str(item)
    if isinstance(value, (str, int, float, bool)):
        return value
    return str(value)


def decode_attrs(attrs: h5py.AttributeManager) -> dict[str, AttrValue]:
    """HDF5 attributes as plain Python values (bytes decoded, numpy scalars unwrapped)."""
    return {k: _decode(v) for k, v in attrs.items()}


def _read_fields(group: h5py.Group, cls: type[_R]) -> _R:
    """A record of type ``cls`` from a group written by :func:`_write_fields`.

    Stored fields that ``cls`` does not name are dropped (the key check refuses a file of
    another package or schema version before it is decoded, so there are none), except for
    a ``cls`` with an ``extra`` field, which gets them.
    """
    attrs = decode_attrs(group.attrs)
    none_fields = set(json.loads(str(attrs.get("none_fields", "[]"))))
    json_fields = set(json.loads(str(attrs.get("json_fields", "[]"))))

    def value(name: str) -> object:
        if name in group:
            return group[name][()]
        if name in json_fields:
            return json.loads(str(attrs[name]))
        return attrs[name]

    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    stored = (set(group.keys()) | set(attrs) | none_fields) - _BOOKKEEPING
    kwargs: dict[str, object] = {}
    for name, f in fields.items():
        if name == "extra":
            continue
        if name in none_fields:
            kwargs[name] = None
        elif name in group or name in attrs:
            kwargs[name] = value(name)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise CacheError(
                f"{group.file.filename}: {group.name} lacks field {name!r} of {cls.__name__}; "
                "the file predates this package version: rebuild it with --force"
            )
    if "extra" in fields:
        kwargs["extra"] = {
            name: None if name in none_fields else value(name)
            for name in sorted(stored - set(fields))
        }
    return cls(**kwargs)


def read_moments_group(group: h5py.Group) -> dict[str, Moments]:
    """The ``moments/`` group of one IMU."""
    return {
        name: Moments(int(sub.attrs["count"]), sub["mean"][()], sub["m2"][()])
        for name, sub in group.items()
    }


def _read_raw(group: h5py.Group) -> RawImu:
    raw = group["raw"]
    return RawImu(
        topic=str(_decode(group.attrs["topic"])),
        t=raw["t"][()],
        t_record=raw["t_record"][()],
        acc=raw["acc"][()],
        gyro=raw["gyro"][()],
        valid=raw["valid"][()].astype(bool),
        acc_unit_detected=str(_decode(group.attrs["acc_unit_detected"])),
        report=_json_object(_decode(raw.attrs["report_json"])),
        q_wxyz=raw["q_wxyz"][()] if "q_wxyz" in raw else None,
    )


def _read_corrected(windows: h5py.Group) -> CorrectedLabels | None:
    if "corrected" not in windows:
        return None
    group = windows["corrected"]
    source = _json_object(_decode(group.attrs.get("source_json", "{}")))
    return CorrectedLabels(
        biases=_read_fields(group["biases"], WindowBiases),
        bias_acc_denoised=group["bias_acc_denoised"][()],
        bias_gyro_denoised=group["bias_gyro_denoised"][()],
        E_acc=group["E_acc"][()],
        E_gyro=group["E_gyro"][()],
        source={str(k): str(v) for k, v in source.items()},
    )


def read_derived(group: h5py.Group) -> dict[str, object]:
    """The ``derived_json`` attribute of one IMU group (empty when absent)."""
    return _json_object(_decode(group.attrs.get("derived_json", "{}")))


def read_imu_group(group: h5py.Group, name: str) -> PreparedImu:
    """Decode ``/imu/<name>`` into a :class:`PreparedImu` (no key check).

    Raises:
        CacheError: A field of a record is missing.
        KeyError: A dataset of the layout is missing (the caller names the file).
    """
    windows = group["windows"]
    raw = _read_raw(group)
    return PreparedImu(
        name=name,
        topic=raw.topic,
        t=group["t"][()],
        acc=group["acc"][()],
        gyro=group["gyro"][()],
        track=_read_fields(group["track"], PoseTrack),
        windows=Windows(*(windows[k][()] for k in ("start", "stop", "t0", "t1"))),
        preint=_read_fields(windows["preint"], Preintegrated),
        alpha_gt=windows["alpha_gt"][()],
        beta_gt=windows["beta_gt"][()],
        gamma_gt_wxyz=windows["gamma_gt_wxyz"][()],
        biases=_read_fields(windows["biases"], WindowBiases),
        bias_acc_denoised=windows["bias_acc_denoised"][()],
        bias_gyro_denoised=windows["bias_gyro_denoised"][()],
        valid=windows["valid"][()].astype(bool),
        imu_valid=group["imu_valid"][()].astype(bool),
        calibration=read_calibration_group(group["calibration"]),
        config=settings_from_json(str(_decode(group.attrs["config_json"]))),
        acc_unit_detected=raw.acc_unit_detected,
        report=_json_object(_decode(group.attrs["report_json"])),
        raw=raw,
        moments=read_moments_group(group["moments"]),
        extra=_read_fields(group["extra"], _Extra).extra if "extra" in group else {},
        corrected=_read_corrected(windows),
        derived=read_derived(group),
    )


def read_calibration_group(group: h5py.Group) -> Calibration:
    """The ``calibration/`` group of one IMU."""
    return _read_fields(group, Calibration)


def read_vicon_group(group: h5py.Group) -> tuple[ViconRaw, np.ndarray]:
    """``/vicon`` as ``(ViconRaw(t, p, q_wxyz), valid)``."""
    poses = ViconRaw(group["t"][()], group["p"][()], group["q_wxyz"][()])
    return poses, group["valid"][()].astype(bool)


@dataclasses.dataclass(frozen=True)
class _Extra:
    extra: dict[str, object] = dataclasses.field(default_factory=dict)


# --------------------------------------------------------------------------- opening


def _not_hdf5_error(path: Path, exc: OSError) -> CacheError:
    """The error for a file h5py cannot open; a ROS bag given by mistake gets its own hint."""
    try:
        with open(path, "rb") as handle:
            is_bag = handle.read(13).startswith(b"#ROSBAG")
    except OSError:
        is_bag = False
    if is_bag:
        return CacheError(
            f"{path}: this is a ROS bag, not a prepared HDF5 file; convert it first with "
            f"`python -m helmetposer_data.prepare --bag {path} --out OUT.h5` (or convert_bag) "
            "and open OUT.h5"
        )
    return CacheError(
        f"{path}: not a readable HDF5 cache ({exc}); delete it and run the conversion again"
    )


@contextlib.contextmanager
def open_file(path: Path) -> Iterator[tuple[h5py.File, dict[str, AttrValue]]]:
    """Open a prepared file for reading (no key check); yields the file and its root attrs.

    Raises:
        CacheError: No such file, or not an HDF5 file (a ROS bag gets its own hint).
    """
    if not path.is_file():
        raise CacheError(
            f"{path}: no such cache file; create it with "
            f"`python -m helmetposer_data.prepare --bag BAG --out {path}`"
        )
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise _not_hdf5_error(path, exc) from None
    with h5:
        yield h5, decode_attrs(h5.attrs)
