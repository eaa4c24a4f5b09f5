"""The prepare summary: per sequence and IMU, then over the dataset (what ``prepare`` prints).

Per sequence-IMU (:func:`format_result`): windows and invalid windows by reason code
(``screening.REASONS``), the world tilt [deg], the clock drift [ppm], the stamp jitter the
re-timing removed (IMU / Vicon, RMS [ms]), the calibration figures and where the calibration
comes from (estimated, the helmet's, given), and with intrinsics their scale errors [%].

Over the dataset (:func:`summarize`, :func:`format_dataset`): per IMU the helmet calibration's
spread over the recordings (RMS and largest angle [deg] and lever-arm distance [mm]), the
recordings that use the helmet's calibration, the device intrinsics (scale errors [%] and
their spread over the recordings) and the drift range; per subject (one session, one Vicon
floor calibration) the tilt and its consistency over the subject's recordings.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from helmetposer_data import registry
from helmetposer_data.cache import ImuSummary
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.prepare.run import PrepareResult, helmets_of

if TYPE_CHECKING:  # annotations only: importing them would pull in scipy
    from helmetposer_data.groundtruth.intrinsics import IntrinsicsEstimate
    from helmetposer_data.prepare.helmet import ImuHelmet

__all__ = [
    "DatasetSummary",
    "TiltConsistency",
    "format_dataset",
    "format_result",
    "summarize",
]


@dataclass(frozen=True)
class TiltConsistency:
    """The world tilt over one subject's recordings (one session, one floor calibration).

    Attributes:
        subject: Subject id (``"?"`` for sequences outside the registry).
        sequences: The recordings (with an applied tilt).
        mean_deg: Magnitude of the mean tilt vector [deg].
        spread_deg: RMS deviation of the recordings' tilt vectors (both IMUs) from it [deg].
        n: Tilt estimates used (recordings x IMUs).
    """

    subject: str
    sequences: tuple[str, ...]
    mean_deg: float
    spread_deg: float
    n: int


@dataclass(frozen=True)
class DatasetSummary:
    """What ``prepare`` reports over the dataset.

    Attributes:
        helmets: IMU name -> the helmet's calibration, its spread, the device intrinsics.
        tilt: Subject -> tilt consistency over the subject's recordings.
        drift_ppm: IMU name -> clock drift of each recording [ppm].
        fallbacks: IMU name -> sequences prepared with the helmet's calibration.
    """

    helmets: dict[str, ImuHelmet]
    tilt: dict[str, TiltConsistency]
    drift_ppm: dict[str, dict[str, float]]
    fallbacks: dict[str, tuple[str, ...]]


def _subject(sequence_id: str) -> str:
    seq = registry.SEQUENCES.get(sequence_id)
    return seq.subject.id if seq is not None else "?"


def _tilt(results: Sequence[PrepareResult]) -> dict[str, TiltConsistency]:
    vectors: dict[str, list[tuple[str, np.ndarray]]] = {}
    for r in results:
        for s in r.summary.values():
            if len(s.tilt_angles_deg) == 2:
                vectors.setdefault(_subject(r.sequence_id), []).append(
                    (r.sequence_id, np.asarray(s.tilt_angles_deg, dtype=float))
                )
    out = {}
    for subject, found in sorted(vectors.items()):
        v = np.stack([a for _, a in found])
        mean = v.mean(axis=0)
        spread = float(np.sqrt(np.mean(np.sum((v - mean) ** 2, axis=1))))
        seqs = tuple(dict.fromkeys(seq for seq, _ in found))
        out[subject] = TiltConsistency(subject, seqs, float(np.linalg.norm(mean)), spread, len(v))
    return out


def summarize(
    results: Sequence[PrepareResult], settings: GroundTruthConfig | None = None
) -> DatasetSummary:
    """The dataset figures of a batch of prepared sequences (their files' summaries)."""
    settings = settings or GroundTruthConfig()
    summaries = {r.sequence_id: r.summary for r in results if r.error is None}
    drift: dict[str, dict[str, float]] = {}
    fallbacks: dict[str, list[str]] = {}
    for seq, per_imu in summaries.items():
        for imu, s in per_imu.items():
            drift.setdefault(imu, {})[seq] = s.clock_drift_ppm
            if s.calibration_source == "dataset":
                fallbacks.setdefault(imu, []).append(seq)
    return DatasetSummary(
        helmets=helmets_of(summaries, settings),
        tilt=_tilt(results),
        drift_ppm=drift,
        fallbacks={imu: tuple(seqs) for imu, seqs in fallbacks.items()},
    )


def _percent(values: Sequence[object], sign: str = "+") -> str:
    return " ".join(
        f"{100 * float(v):{sign}.2f}" if isinstance(v, (int, float)) else "held" for v in values
    )


def _scale(report: object) -> str:
    if not isinstance(report, Mapping):
        return "not determined"
    return f"[{_percent(report.get('scale', []))}] %"


def _reasons(s: ImuSummary) -> str:
    counts = [f"{name} {n}" for name, n in s.n_by_reason.items() if name != "valid" and n]
    return f" ({', '.join(counts)})" if counts else ""


def _aiding(s: ImuSummary) -> str:
    """``Vicon aided ...``: per kind its cut-off, or why it was not aided (never silent)."""
    parts = []
    for kind in ("positions", "rotations"):
        done = s.vicon_aiding.get(kind)
        if not isinstance(done, Mapping):
            continue
        if done.get("applied"):
            parts.append(f"{kind} at {_number_text(done.get('cutoff_hz'))} Hz")
        elif done.get("reason") != "off":
            parts.append(f"{kind} NOT aided ({done.get('reason')})")
    return "Vicon aided: " + ", ".join(parts) if parts else ""


def _number_text(value: object) -> str:
    return f"{value:.1f}" if isinstance(value, (int, float)) else "?"


def _imu_line(name: str, s: ImuSummary) -> str:
    jitter = "/".join(f"{s.jitter_removed_ms.get(k, 0.0):.2f}" for k in ("imu", "vicon"))
    tilt = f"{s.tilt_deg:.3f} deg" if s.tilt_angles_deg else "not applied"
    parts = [
        f"{name}: {s.windows} windows, {s.invalid} invalid{_reasons(s)}",
        f"tilt {tilt}, drift {s.clock_drift_ppm:+.1f} ppm, jitter removed {jitter} ms "
        "(IMU/Vicon RMS)",
        f"calibration {s.calibration_source}: gyro-vs-Vicon rate angle RMS "
        f"{s.rotation_residual_deg:.2f} deg, offset {s.time_offset_ms:+.1f} ms, lever arm "
        f"{s.lever_arm_cm:.1f} cm, quality {s.quality:.3f}",
        f"gravity {s.gravity:.4f} m/s^2",
    ]
    aiding = _aiding(s)
    if aiding:
        parts.append(aiding)
    if s.intrinsics is not None:
        parts.append(
            f"intrinsics scale gyro {_scale(s.intrinsics.get('gyro'))}, "
            f"accel {_scale(s.intrinsics.get('accel'))}"
        )
    return "; ".join(parts)


def format_result(result: PrepareResult) -> list[str]:
    """Lines of one sequence: one per IMU, then its notes (or the error)."""
    if result.error:
        lines = [f"{result.sequence_id}  FAILED: {result.error}"]
    else:
        lines = [f"{result.sequence_id}  " + _imu_line(n, s) for n, s in result.summary.items()]
    lines.extend(f"{result.sequence_id}  note: {note}" for note in result.notes)
    return lines


def _device_line(imu: str, sensor: str, est: IntrinsicsEstimate | None) -> str:
    if est is None:
        return f"  {imu} {sensor} intrinsics: not determined"
    scale = _percent(
        [v if ok else None for v, ok in zip(est.scale, np.diag(est.excited), strict=True)]
    )
    spread = "n/a (one recording)"
    if est.spread is not None:
        spread = f"[{_percent(list(np.diag(est.spread)), '')}] %"
    worst = float(np.nanmax(np.where(est.excited, est.standard_error, np.nan)))
    return (
        f"  {imu} {sensor} intrinsics over {est.n_recordings} recordings: scale [{scale}] % "
        f"(1-sigma <= {100 * worst:.3f} %), spread over the recordings {spread}"
    )


def format_dataset(summary: DatasetSummary) -> list[str]:
    """Lines of the dataset figures (helmet calibration, devices, tilt by subject)."""
    lines = []
    for imu, helmet in summary.helmets.items():
        spread = helmet.spread()
        if helmet.calibration is None:
            lines.append(f"  {imu} helmet calibration: fewer than 2 recordings calibrate it well")
        else:
            lines.append(
                f"  {imu} helmet calibration over {len(helmet.recordings)} recordings: rotation "
                f"spread {spread['rotation_rms_deg']:.3f} deg RMS "
                f"({spread['rotation_max_deg']:.3f} max), lever arm "
                f"{spread['lever_arm_rms_mm']:.1f} mm RMS ({spread['lever_arm_max_mm']:.1f} max)"
            )
        for seq, why in helmet.weak.items():
            lines.append(f"  {imu} weak calibration in {seq}: {why}")
        if summary.fallbacks.get(imu):
            lines.append(
                f"  {imu} uses the helmet's calibration in: {','.join(summary.fallbacks[imu])}"
            )
        drifts = list(summary.drift_ppm.get(imu, {}).values())
        if drifts:
            lines.append(
                f"  {imu} clock drift {min(drifts):+.1f} .. {max(drifts):+.1f} ppm over "
                f"{len(drifts)} recordings"
            )
        if helmet.device is not None:
            lines.append(_device_line(imu, "gyro", helmet.device.gyro))
            lines.append(_device_line(imu, "accel", helmet.device.accel))
    for subject, tilt in summary.tilt.items():
        lines.append(
            f"  subject {subject} world tilt {tilt.mean_deg:.3f} deg, spread {tilt.spread_deg:.3f} "
            f"deg over {len(tilt.sequences)} recordings ({tilt.n} estimates)"
        )
    return ["dataset:", *lines] if lines else []
