"""Reading prepared files, key-checked: a stale or foreign file is refused with the fix.

None of these imports scipy or the ground-truth pipeline (a test checks it in a fresh
interpreter), so a training process that only reads prepared files stays light.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np

from helmetposer_data.cache.key import key_mismatch, rebuild_hint
from helmetposer_data.cache.model import (
    AttrValue,
    CacheError,
    ImuSummary,
    Moments,
    PreparedSequence,
)
from helmetposer_data.cache.schema import (
    decode_attrs,
    open_file,
    read_calibration_group,
    read_derived,
    read_imu_group,
    read_moments_group,
    read_vicon_group,
)
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.groundtruth.records import Calibration

__all__ = ["open_sequence", "read_arrays", "read_calibration", "read_moments", "read_summary"]


@contextlib.contextmanager
def _open_checked(
    path: Path, settings: GroundTruthConfig | None = None, sha: str | None = None
) -> Iterator[tuple[h5py.File, dict[str, AttrValue]]]:
    """Open a prepared file after checking its key; yields the file and its attributes."""
    with open_file(path) as (h5, attrs):
        reason = key_mismatch(attrs, settings=settings)
        if reason is None and sha is not None and attrs.get("source_bag_sha256") != sha:
            reason = "it was built from another bag (sha256 differs)"
        if reason:
            raise CacheError(f"{path}: cache key mismatch: {reason}; {rebuild_hint(path, attrs)}")
        yield h5, attrs


def _imu_group(h5: h5py.File, path: Path, imu: str) -> h5py.Group:
    if imu not in h5["imu"]:
        raise CacheError(f"{path}: no IMU {imu!r}; the file has {sorted(h5['imu'])}")
    group = h5["imu"][imu]
    assert isinstance(group, h5py.Group)
    return group


def _layout_error(path: Path, missing: KeyError) -> CacheError:
    return CacheError(
        f"{path}: the file lacks {missing} (written by another layout); rebuild it with "
        f"`python -m helmetposer_data.prepare --bag BAG --out {path} --force`"
    )


def open_sequence(
    path: str | os.PathLike[str],
    *,
    settings: GroundTruthConfig | None = None,
    bag_sha256: str | None = None,
) -> PreparedSequence:
    """Read a prepared sequence written by ``convert_bag``.

    Args:
        path: The prepared HDF5 file.
        settings: When given, the file must have been built with these settings.
        bag_sha256: When given, the file must have been built from this bag.

    Returns:
        The sequence with every array as numpy.

    Raises:
        CacheError: The file is missing, unreadable, incomplete, or its key (schema or
            package version, settings, bag) does not match; the message says how to rebuild.
    """
    path = Path(path).expanduser()
    with _open_checked(path, settings, bag_sha256) as (h5, attrs):
        try:
            imus = {name: read_imu_group(group, name) for name, group in h5["imu"].items()}
            vicon, vicon_valid = read_vicon_group(h5["vicon"])
        except KeyError as exc:  # a layout this version does not know: never half-read it
            raise _layout_error(path, exc) from None
    return PreparedSequence(
        id=str(attrs["sequence_id"]),
        path=path,
        attrs=attrs,
        imus=imus,
        vicon=vicon,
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
    """The normalisation moments stored for one IMU (``PreparedImu.moments``), IMU frame."""
    path = Path(path)
    with _open_checked(path) as (h5, _):
        try:
            return read_moments_group(_imu_group(h5, path, imu)["moments"])
        except KeyError as exc:
            raise _layout_error(path, exc) from None


def read_calibration(path: str | os.PathLike[str], imu: str) -> Calibration:
    """The calibration stored for one IMU (``PreparedImu.calibration``)."""
    path = Path(path)
    with _open_checked(path) as (h5, _):
        try:
            return read_calibration_group(_imu_group(h5, path, imu)["calibration"])
        except KeyError as exc:
            raise _layout_error(path, exc) from None


def _mean_or_none(values: np.ndarray, valid: np.ndarray) -> tuple[float, ...] | None:
    return tuple(float(v) for v in values[valid].mean(axis=0)) if valid.any() else None


def _number(value: object, default: float = float("nan")) -> float:
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return default


def _mapping(value: object) -> dict[str, object]:
    return {str(k): v for k, v in value.items()} if isinstance(value, dict) else {}


def _jitter_ms(report: dict[str, object]) -> dict[str, float]:
    retiming = _mapping(report.get("retiming"))
    return {
        stream: _number(_mapping(retiming.get(stream)).get("jitter_rms_ms"), 0.0)
        for stream in ("imu", "vicon")
        if stream in retiming
    }


def _imu_summary(group: h5py.Group) -> ImuSummary:
    cal = read_calibration_group(group["calibration"])
    valid = group["windows/valid"][()].astype(bool)
    report = _json_report(group)
    tilt = _mapping(report.get("world_tilt"))
    angles = tilt.get("angles_deg")
    applied = bool(tilt.get("applied", False))
    intrinsics = report.get("intrinsics")
    return ImuSummary(
        windows=int(valid.shape[0]),
        invalid=int((~valid).sum()),
        rotation_residual_deg=float(np.degrees(cal.rotation_residual_rad)),
        time_offset_ms=1e3 * float(cal.time_offset_s),
        lever_arm_cm=100.0 * float(np.linalg.norm(cal.p_HI)),
        quality=float(cal.quality),
        mean_bias_acc=_mean_or_none(group["windows/biases/bias_acc"][()], valid),
        mean_bias_gyro=_mean_or_none(group["windows/biases/bias_gyro"][()], valid),
        n_by_reason={
            str(k): int(_number(v, 0)) for k, v in _mapping(report.get("n_by_reason")).items()
        },
        tilt_deg=(_number(tilt.get("tilt_deg")) if applied else 0.0) if tilt else float("nan"),
        tilt_angles_deg=tuple(float(a) for a in angles)
        if applied and isinstance(angles, list)
        else (),
        clock_drift_ppm=_number(report.get("clock_drift_ppm"), 0.0),
        jitter_removed_ms=_jitter_ms(report),
        calibration=cal,
        clock_prior_s=_number(report.get("clock_prior_s")),
        intrinsics=_mapping(intrinsics) if isinstance(intrinsics, dict) else None,
        derived=read_derived(group),
        gravity=_number(_json_attr(group, "config_json").get("gravity")),
        vicon_aiding=_mapping(report.get("vicon_aiding")),
    )


def _json_attr(group: h5py.Group, name: str) -> dict[str, object]:
    value = json.loads(str(decode_attrs(group.attrs).get(name, "{}")))
    return _mapping(value)


def _json_report(group: h5py.Group) -> dict[str, object]:
    text = decode_attrs(group.attrs).get("report_json", "{}")
    value = json.loads(str(text))
    return _mapping(value)


def read_summary(path: str | os.PathLike[str]) -> dict[str, ImuSummary]:
    """Windows, reason counts, calibration, tilt, clock and intrinsics figures per IMU.

    Reads a few kilobytes (not the sample arrays), so summarising a batch costs nothing.
    """
    path = Path(path)
    out: dict[str, ImuSummary] = {}
    with _open_checked(path) as (h5, _):
        try:
            for name, group in h5["imu"].items():
                out[name] = _imu_summary(group)
        except KeyError as exc:
            raise _layout_error(path, exc) from None
    return out
