"""Types, settings and results of :mod:`groundtruth.intrinsics` (see its docstring)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Literal, Protocol, TypedDict, cast, get_args

import numpy as np

from helmetposer_data import so3
from helmetposer_data.errors import HelmetPoserError

Sensor = Literal["gyro", "accel"]
#: The sensors of an IMU.
SENSORS: tuple[Sensor, ...] = get_args(Sensor)
Loss = Literal["tukey", "huber", "none"]
#: The robust losses of the fit.
LOSSES: tuple[Loss, ...] = get_args(Loss)

#: Length of a bias segment per sensor [s]: the bias is held constant over it. Longer segments
#: keep more of the head motion as excitation; over them an ICM-40609's bias drifts (random
#: walk) about 0.2 mrad/s (gyroscope, 4 s) and 3 mm/s^2 (accelerometer, 2 s), below the white
#: noise. On the twin (walk, run) the pipeline's 0.5 s windows scatter 2-5x more than these
#: and miss the targets (worst element 0.3 %); 4 s against 2 s cuts the gyroscope's scatter
#: by a third and does not help the accelerometer.
DEFAULT_SEGMENT_S: dict[Sensor, float] = {"gyro": 4.0, "accel": 2.0}
#: Cut-off of the low-pass applied to both measurement and truth [Hz]: half the pipeline's
#: rotation smoothing (6 Hz), below which the smoothed Vicon truth is faithful.
DEFAULT_LOWPASS_HZ = 3.0
#: Integrations (from each segment's start) applied to both sides: 1 whitens the Vicon rate
#: noise (derivative of an orientation noise).
DEFAULT_INTEGRATION_ORDER = 1
#: An element whose standard error exceeds this is not excited and held at 0.
HOLD_STANDARD_ERROR = 0.005
#: Length of a block of the delete-one-block jackknife [s] (consecutive bias segments). The
#: residuals are correlated over a gait cycle and a head turn (motion-correlated truth
#: errors) and neighbouring segments share an integration boundary (anti-correlated), so a
#: block must span several seconds of motion. Chosen on 40 + 30 train-like twin recordings of
#: 120 s (subjects E, F, seeds not those of the reported benchmark): per-segment blocks (2 /
#: 4 s) covered 0.86 of the accelerometer scales within 2 SE, 8 s 0.88-0.89, 16 s 0.88-0.91,
#: 20 s 0.90-0.92, 30 s 0.93-0.95 with SEs noisier (RMS z 1.1-1.6, four blocks).
JACKKNIFE_BLOCK_S = 20.0
#: Fewer blocks than this are not used: shorter recordings get shorter blocks.
MIN_JACKKNIFE_BLOCKS = 6
#: Tuning constants of the robust losses, in units of the robust residual scale.
TUKEY_C = 4.685
HUBER_C = 1.345
#: A sample whose final robust weight is below this counts as an outlier.
OUTLIER_WEIGHT = 0.1
#: Iteratively re-weighted least-squares: iterations at most and tolerance on E.
MAX_ITERATIONS = 50
TOLERANCE = 1e-6
#: Segments with fewer usable samples are left out; fewer segments than this is an error.
MIN_SEGMENT_SAMPLES = 20
MIN_SEGMENTS = 5
#: A sample interval longer than this many median intervals breaks the data (a dropout).
GAP_FACTOR = 2.5


class IntrinsicsError(HelmetPoserError, ValueError):
    """The intrinsics cannot be estimated from these data (the message says why and how)."""


class NotExcitedError(IntrinsicsError):
    """The data are usable but excite no element of E (every one held).

    Attributes:
        n_samples: Samples the fit used.
        n_segments: Bias segments the fit used.
    """

    def __init__(self, message: str, n_samples: int = 0, n_segments: int = 0) -> None:
        super().__init__(message)
        self.n_samples = n_samples
        self.n_segments = n_segments


class TrackLike(Protocol):
    """What :func:`truth_from_track` reads of a pose track in the IMU frame (``PoseTrack``)."""

    @property
    def q_wxyz(self) -> np.ndarray:
        """(N,4) orientation IMU -> world, scalar first."""

    @property
    def a(self) -> np.ndarray | None:
        """(N,3) acceleration in the world frame [m/s^2], gravity not included."""

    @property
    def omega_body(self) -> np.ndarray:
        """(N,3) angular rate in the IMU frame [rad/s]."""

    @property
    def alpha_body(self) -> np.ndarray | None:
        """(N,3) angular acceleration in the IMU frame [rad/s^2] (for the lever arm)."""


class IntrinsicsReport(TypedDict):
    """JSON-friendly summary of an :class:`IntrinsicsEstimate` (its ``to_dict``)."""

    sensor: str
    label: str
    E: list[list[float]]
    standard_error: list[list[float | None]]
    excited: list[list[bool]]
    scale: list[float]
    absorbed_rotation_deg: list[float]
    residual_rms: list[float]
    residual_rms_uncorrected: list[float]
    n_samples: int
    n_segments: int
    n_outliers: int
    n_recordings: int
    spread: list[list[float | None]] | None
    between_recording_std: list[list[float | None]] | None
    covariance: list[list[float]]
    truth_correction: list[float]
    truth_correction_std: list[float]


@dataclass(frozen=True)
class IntrinsicsEstimate:
    """Estimated intrinsics of one sensor (one recording, or a device's recordings combined).

    Attributes:
        sensor: ``"gyro"`` or ``"accel"``.
        E: (3,3) scale (diagonal) and cross-axis (off-diagonal) errors, ``M = I + E``;
            elements that are not excited are exactly 0.
        standard_error: (3,3) standard error of each element (inf where held).
        excited: (3,3) the motion determines the element (else it is held at 0).
        covariance: (9,9) covariance of ``E.ravel()`` (zero rows/columns where held).
        residual_rms: (3,) RMS of ``truth - correct(meas)``, both low-passed as in the fit,
            minus its per-segment mean, over the inlier samples [rad/s or m/s^2] (includes
            the truth's own noise).
        residual_rms_uncorrected: (3,) the same without the correction.
        n_samples: Samples used (inside a kept segment).
        n_segments: Bias segments used.
        n_outliers: Samples the robust loss rejected (weight below :data:`OUTLIER_WEIGHT`).
        label: Where the estimate comes from (e.g. ``"A_w/livox"``), for messages and reports.
        n_recordings: Recordings combined (1 for a single recording).
        spread: (3,3) standard deviation across the combined recordings of each element
            (NaN where fewer than two recordings excite it); None for a single recording.
        truth_correction: (m,) the shared truth parameters estimated jointly with E (the
            ``truth_jacobian`` of :func:`estimate_intrinsics`, e.g. a lever-arm correction
            [m]): the truth that fits is ``truth + J truth_correction``; empty when none.
        truth_correction_std: (m,) their standard errors (cluster-robust).
    """

    sensor: Sensor
    E: np.ndarray
    standard_error: np.ndarray
    excited: np.ndarray
    covariance: np.ndarray
    residual_rms: np.ndarray
    residual_rms_uncorrected: np.ndarray
    n_samples: int
    n_segments: int
    n_outliers: int
    label: str = ""
    n_recordings: int = 1
    spread: np.ndarray | None = None
    between_recording_std: np.ndarray | None = None
    truth_correction: np.ndarray = field(default_factory=lambda: np.zeros(0))
    truth_correction_std: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @classmethod
    def all_held(
        cls, sensor: Sensor, *, n_samples: int = 0, n_segments: int = 0, label: str = ""
    ) -> IntrinsicsEstimate:
        """An estimate that holds every element (E = 0): the data excite none of them.

        What a recording without enough motion for any element gives (real EuRoC's
        accelerometer): corrected labels then use E = 0 for this sensor and say so.
        """
        return cls(
            sensor=sensor,
            E=np.zeros((3, 3)),
            standard_error=np.full((3, 3), np.inf),
            excited=np.zeros((3, 3), dtype=bool),
            covariance=np.zeros((9, 9)),
            residual_rms=np.full(3, np.nan),
            residual_rms_uncorrected=np.full(3, np.nan),
            n_samples=n_samples,
            n_segments=n_segments,
            n_outliers=0,
            label=label,
        )

    @property
    def held(self) -> list[str]:
        """Names of the held elements (``"xz"``: row x, column z), row by row."""
        return ["xyz"[i] + "xyz"[j] for i in range(3) for j in range(3) if not self.excited[i, j]]

    @property
    def scale(self) -> np.ndarray:
        """(3,) scale-factor errors (the diagonal of E)."""
        return np.asarray(np.diag(self.E).copy())

    @property
    def symmetric(self) -> np.ndarray:
        """(3,3) symmetric part of E: scale and cross-axis, the device's intrinsics."""
        return np.asarray(0.5 * (self.E + self.E.T))

    @property
    def absorbed_rotation_rad(self) -> np.ndarray:
        """(3,) rotation vector of E's antisymmetric part, ``[theta]x`` (absorbed by R_HI)."""
        anti = 0.5 * (self.E - self.E.T)
        return np.array([anti[2, 1], anti[0, 2], anti[1, 0]])

    def rotated(self, phi: np.ndarray) -> IntrinsicsEstimate:
        """The estimate in the IMU frame turned by ``Exp(phi)`` (``R_HI -> R_HI Exp(phi)``).

        The truth in the new frame is ``Exp(-phi)`` times the old one, so ``M -> M Exp(phi)``
        (``E -> E + [phi]x`` to first order); held elements stay held (0).
        """
        R = so3.exp(np.asarray(phi, dtype=np.float64))
        free = self.excited.ravel()
        E = np.where(self.excited, (np.eye(3) + self.E) @ R - np.eye(3), 0.0)
        K = np.kron(np.eye(3), R.T)  # vec_r(A R) = (I kron R^T) vec_r(A)
        cov = K @ self.covariance @ K.T
        cov[~free, :] = 0.0
        cov[:, ~free] = 0.0
        return replace(self, E=E, covariance=cov, standard_error=standard_error_of(cov, free))

    def to_dict(self) -> IntrinsicsReport:
        """JSON-friendly summary (standard errors of held elements and missing spreads: None)."""
        return IntrinsicsReport(
            sensor=self.sensor,
            label=self.label,
            E=self.E.tolist(),
            standard_error=finite_or_none(self.standard_error),
            excited=self.excited.tolist(),
            scale=self.scale.tolist(),
            absorbed_rotation_deg=np.degrees(self.absorbed_rotation_rad).tolist(),
            residual_rms=self.residual_rms.tolist(),
            residual_rms_uncorrected=self.residual_rms_uncorrected.tolist(),
            n_samples=self.n_samples,
            n_segments=self.n_segments,
            n_outliers=self.n_outliers,
            n_recordings=self.n_recordings,
            spread=None if self.spread is None else finite_or_none(self.spread),
            between_recording_std=None
            if self.between_recording_std is None
            else finite_or_none(self.between_recording_std),
            covariance=self.covariance.tolist(),
            truth_correction=self.truth_correction.tolist(),
            truth_correction_std=self.truth_correction_std.tolist(),
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> IntrinsicsEstimate:
        """Inverse of :meth:`to_dict` (e.g. an estimate stored in a prepared file's report).

        Raises:
            IntrinsicsError: A key is missing or a value has the wrong shape.
        """
        try:
            sensor = data["sensor"]
            if sensor not in SENSORS:
                raise ValueError(f"sensor {sensor!r}")
            spread = data.get("spread")
            tau = data.get("between_recording_std")
            est = cls(
                sensor=sensor,
                E=_matrix(data["E"], (3, 3)),
                standard_error=_matrix(data["standard_error"], (3, 3)),
                excited=np.asarray(data["excited"], dtype=bool).reshape(3, 3),
                covariance=_matrix(data["covariance"], (9, 9)),
                residual_rms=_matrix(data["residual_rms"], (3,)),
                residual_rms_uncorrected=_matrix(data["residual_rms_uncorrected"], (3,)),
                n_samples=int(cast(int, data["n_samples"])),
                n_segments=int(cast(int, data["n_segments"])),
                n_outliers=int(cast(int, data["n_outliers"])),
                label=str(data.get("label", "")),
                n_recordings=int(cast(int, data.get("n_recordings", 1))),
                spread=None if spread is None else _matrix(spread, (3, 3), np.nan),
                between_recording_std=None if tau is None else _matrix(tau, (3, 3), np.nan),
                truth_correction=_matrix(data.get("truth_correction", []), (-1,)),
                truth_correction_std=_matrix(data.get("truth_correction_std", []), (-1,)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise IntrinsicsError(
                f"not an intrinsics report ({exc}); give the to_dict() of an IntrinsicsEstimate"
            ) from None
        return est


@dataclass(frozen=True)
class RegressionSystem:
    """The linear system :func:`estimate_intrinsics` solves, after filtering and integration.

    ``response = regressor @ D.T + nuisance + error`` with ``D = M^-1 - I`` and, per segment,
    a polynomial nuisance ``basis @ c_k`` (per axis). ``truth_regressor`` (the integrated
    truth) serves the excitation check only.

    Attributes:
        regressor: (n,3) filtered, integrated measurement.
        truth_regressor: (n,3) filtered, integrated truth.
        response: (n,3) ``truth_regressor - regressor``.
        meas_filtered: (n,3) low-passed measurement (before integration).
        truth_filtered: (n,3) low-passed truth (before integration).
        basis: (n,p+1) nuisance polynomial per sample (powers of the centred segment time).
        segment_start: (K+1,) index of each segment's first row, then n.
        sample: (n,) index of each row in the input arrays.
        segment_of_sample: (N,) segment of every input sample (-1: not used).
        truth_jacobian: (n,3,m) filtered, integrated derivative of the truth with respect to
            ``m`` shared parameters (solved with D), or None.
        jacobian_filtered: (n,3,m) the same, low-passed only (for the residual figures).
    """

    regressor: np.ndarray
    truth_regressor: np.ndarray
    response: np.ndarray
    meas_filtered: np.ndarray
    truth_filtered: np.ndarray
    basis: np.ndarray
    segment_start: np.ndarray
    sample: np.ndarray
    segment_of_sample: np.ndarray
    truth_jacobian: np.ndarray | None = None
    jacobian_filtered: np.ndarray | None = None

    @property
    def n_segments(self) -> int:
        """Number of segments K."""
        return int(self.segment_start.shape[0] - 1)

    @property
    def segment(self) -> np.ndarray:
        """(n,) segment of each row."""
        return np.repeat(np.arange(self.n_segments), np.diff(self.segment_start))

    def dense_design(self) -> np.ndarray:
        """(n, 3 + K(p+1)) the explicit design ``[regressor | per-segment basis]`` (benchmarks)."""
        n, p1 = self.basis.shape
        nuisance = np.zeros((n, self.n_segments * p1))
        cols = self.segment[:, None] * p1 + np.arange(p1)[None, :]
        nuisance[np.arange(n)[:, None], cols] = self.basis
        return np.concatenate([self.regressor, nuisance], axis=1)


def standard_error_of(cov: np.ndarray, free: np.ndarray) -> np.ndarray:
    """(3,3) standard errors from a (9,9) covariance, inf where held."""
    return np.where(free, np.sqrt(np.clip(np.diag(cov), 0, None)), np.inf).reshape(3, 3)


def finite_or_none(a: np.ndarray) -> list[list[float | None]]:
    """Rows of ``a`` as lists, non-finite values as None (JSON)."""
    return [[float(v) if np.isfinite(v) else None for v in row] for row in a]


def _matrix(value: object, shape: tuple[int, ...], missing: float = np.inf) -> np.ndarray:
    """``value`` (nested lists, None as ``missing``) as a float array of ``shape``."""
    cells = np.asarray(value if isinstance(value, list) else [value], dtype=object).ravel()
    return np.asarray([missing if v is None else v for v in cells], dtype=float).reshape(shape)
