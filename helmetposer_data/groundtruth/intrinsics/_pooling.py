"""Random-effects pooling of one quantity estimated in several recordings (meta-analysis).

The recordings of one device do not estimate one common value within their standard
errors: each has its own deterministic error (the Vicon chain's floor of the accelerometer's
gravity column, the warm-up's effect on the scale factors, what the model leaves out), which
resampling within a recording cannot see (docs/GROUNDTRUTH.md, "Diagnosis of the remaining
under-coverage"). Inverse-variance (fixed-effect) pooling then pulls the pooled value towards
the recordings with the smallest standard errors, whatever their error, and states a standard
error far below the device error (issue 14 item 3: a Livox gravity-column element 8.7 device
SEs off on the twin).

The random-effects model: ``y_i = mu + u_i + e_i`` with ``u_i ~ N(0, tau^2)`` the recording's
own deviation and ``e_i ~ N(0, v_i)`` its estimation error (``v_i`` its squared standard
error). :func:`random_effects` estimates the between-recording variance ``tau^2`` by

- ``"paule_mandel"`` (the default): the ``tau^2 >= 0`` at which the generalized Q statistic
  ``sum w_i (y_i - mu_hat)^2`` with ``w_i = 1 / (v_i + tau^2)`` equals its expectation
  ``k - 1`` (R. C. Paule, J. Mandel, "Consensus values and weighting factors", J. Res. Natl.
  Bur. Stand. 87 (1982) 377-385; recommended by R. DerSimonian, R. Kacker, Contemp. Clin.
  Trials 28 (2007) 105-114, and A. Veroniki et al., Res. Synth. Methods 7 (2016) 55-79);
- ``"dersimonian_laird"``: the method-of-moments estimate from the fixed-effect Q statistic
  (R. DerSimonian, N. Laird, "Meta-analysis in clinical trials", Control. Clin. Trials 7
  (1986) 177-188), ``max(0, (Q - (k - 1)) / (S_1 - S_2 / S_1))``;

then pools with the weights ``w_i = 1 / (v_i + tau^2)``, ``mu_hat = sum w_i y_i / sum w_i``.
Its standard error is the Hartung-Knapp one (J. Hartung, G. Knapp, Stat. Med. 20 (2001)
3875-3889): ``q / sum w_i`` with ``q = sum w_i (y_i - mu_hat)^2 / (k - 1)`` taken at least 1
(the "modified" Knapp-Hartung of G. Knapp, J. Hartung, Stat. Med. 22 (2003) 2693-2710 and
C. Roever, G. Knapp, T. Friede, BMC Med. Res. Methodol. 15 (2015) 99: never below the
random-effects variance ``1 / sum w_i``), and since ``(mu_hat - mu) / SE`` is then Student-t
with ``k - 1`` degrees of freedom, the variance is scaled by ``(t_{k-1} / 2)^2`` at the +-2 SE
level (:func:`t_factor`, which the per-recording jackknife uses too), so that +-2 SE
covers 95.4 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from helmetposer_data.groundtruth.intrinsics._model import IntrinsicsError

TauMethod = Literal["paule_mandel", "dersimonian_laird", "none"]
#: The estimators of the between-recording variance (``"none"``: tau = 0, fixed effect).
TAU_METHODS: tuple[TauMethod, ...] = get_args(TauMethod)
#: The default: Paule-Mandel (chosen on the twin, docs/GROUNDTRUTH.md).
DEFAULT_TAU_METHOD: TauMethod = "paule_mandel"
#: Half-width of the interval the standard error is scaled for, in standard errors.
_COVERAGE_Z = 2.0


@dataclass(frozen=True)
class Pooled:
    """A random-effects pooled value (:func:`random_effects`).

    Attributes:
        mean: The pooled value.
        standard_error: Its standard error, Hartung-Knapp (modified) times the Student-t
            factor of ``k - 1`` degrees of freedom at the +-2 SE level.
        information_standard_error: ``sqrt(1 / sum w_i)``, the random-effects standard error
            without the small-sample correction (what decides whether the recordings
            together determine the value).
        tau: The between-recording standard deviation ``sqrt(tau^2)``.
        q: The generalized Q statistic over ``k - 1`` (1 when the recordings agree as their
            standard errors say).
        n: The number of recordings ``k``.
    """

    mean: float
    standard_error: float
    information_standard_error: float
    tau: float
    q: float
    n: int


def random_effects(
    values: np.ndarray, variances: np.ndarray, *, method: TauMethod = DEFAULT_TAU_METHOD
) -> Pooled:
    """Random-effects pooled value of ``k`` estimates with known variances (module docstring).

    Args:
        values: (k,) the recordings' estimates.
        variances: (k,) their squared standard errors (> 0).
        method: Estimator of ``tau^2`` (:data:`TAU_METHODS`; ``"none"`` pools with inverse
            variances and no small-sample correction, the fixed-effect combination).

    Returns:
        The pooled value. With one estimate: that estimate, its standard error, tau 0.

    Raises:
        IntrinsicsError: No estimates, shapes differ, a variance is not positive and finite,
            or an unknown method.
    """
    y = np.asarray(values, dtype=np.float64).ravel()
    v = np.asarray(variances, dtype=np.float64).ravel()
    if method not in TAU_METHODS:
        raise IntrinsicsError(f"unknown tau method {method!r}; use one of {TAU_METHODS}")
    if y.size == 0 or y.shape != v.shape:
        raise IntrinsicsError(
            f"random_effects needs as many variances as values (got {y.size} and {v.size})"
        )
    if not (np.isfinite(v).all() and (v > 0).all() and np.isfinite(y).all()):
        raise IntrinsicsError("random_effects needs finite values and positive, finite variances")
    k = y.size
    if k == 1 or method == "none":
        w = 1.0 / v
        mean = float(w @ y / w.sum())
        se = math.sqrt(1.0 / w.sum())
        q = float(w @ (y - mean) ** 2) / (k - 1) if k > 1 else 1.0
        return Pooled(mean, se, se, 0.0, q, k)
    tau2 = paule_mandel(y, v) if method == "paule_mandel" else dersimonian_laird(y, v)
    w = 1.0 / (v + tau2)
    mean = float(w @ y / w.sum())
    q = float(w @ (y - mean) ** 2) / (k - 1)
    info_var = 1.0 / float(w.sum())
    variance = max(q, 1.0) * info_var * t_factor(k - 1)
    return Pooled(mean, math.sqrt(variance), math.sqrt(info_var), math.sqrt(tau2), q, k)


def dersimonian_laird(y: np.ndarray, v: np.ndarray) -> float:
    """DerSimonian-Laird moment estimate of ``tau^2`` (>= 0) of values ``y``, variances ``v``."""
    w = 1.0 / v
    mean = w @ y / w.sum()
    q = float(w @ (y - mean) ** 2)
    s1, s2 = float(w.sum()), float(w @ w)
    return max(0.0, (q - (y.size - 1)) / (s1 - s2 / s1))


def paule_mandel(y: np.ndarray, v: np.ndarray) -> float:
    """Paule-Mandel estimate of ``tau^2`` (>= 0): generalized Q equal to ``k - 1``.

    ``Q(tau^2) - (k - 1)`` decreases in ``tau^2``; it is negative at the sample variance
    ``s^2`` of ``y`` (there every weight is below ``1 / s^2`` and the weighted mean minimizes
    the weighted sum of squares), so the root lies in ``[0, s^2]``.
    """
    from scipy.optimize import brentq

    k = y.size

    def excess(tau2: float) -> float:
        w = 1.0 / (v + tau2)
        mean = w @ y / w.sum()
        return float(w @ (y - mean) ** 2) - (k - 1)

    if excess(0.0) <= 0.0:
        return 0.0
    upper = float(np.var(y, ddof=1))
    return float(brentq(excess, 0.0, upper, xtol=1e-12 * upper + 1e-300, rtol=1e-10))


def t_factor(dof: float) -> float:
    """Variance factor ``(t_dof / 2)^2`` at the +-2 SE level (95.4 %), 1 for ``dof < 1``."""
    if dof < 1:
        return 1.0
    from scipy.stats import norm, t

    level = float(norm.cdf(_COVERAGE_Z))
    return float((t.ppf(level, dof) / _COVERAGE_Z) ** 2)
