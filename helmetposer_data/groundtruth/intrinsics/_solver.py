"""The robust fit: nuisance elimination, IRLS, excitation holds, cluster-robust covariance.

Unknowns: the 9 elements of ``D = M^-1 - I`` (row ``i`` maps the measurement onto truth axis
``i``) and ``m`` *shared* truth parameters ``delta`` (e.g. a lever-arm correction), whose
regressor columns ``-J`` couple the three rows. With ``m = 0`` the rows decouple and each is
a 3-unknown weighted least-squares problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from helmetposer_data.groundtruth.intrinsics._model import (
    HUBER_C,
    MAX_ITERATIONS,
    TOLERANCE,
    TUKEY_C,
    Loss,
    RegressionSystem,
)
from helmetposer_data.groundtruth.intrinsics._pooling import t_factor
from helmetposer_data.robust import robust_std

_HOLD_ROUNDS = 4


_XM, _XT, _Y = slice(0, 3), slice(3, 6), slice(6, 9)


@dataclass
class _Fit:
    D: np.ndarray  # (3,3) M^-1 - I
    cov_d: np.ndarray  # (9,9) of D.ravel()
    free: np.ndarray  # (9,) estimated (not held)
    weights: np.ndarray  # (n,) final robust weights
    delta: np.ndarray  # (m,) shared truth parameters
    cov_delta: np.ndarray  # (m,m)


@dataclass
class _Moments:
    """The per-segment nuisance eliminated from columns Z under weights w."""

    normal: np.ndarray  # (c,c) weighted normal matrix of Z with the nuisance projected out
    coef: np.ndarray  # (K,p+1,c) per-segment nuisance coefficients of each column


class _Problem:
    """The system's columns ``Z = [regressor, truth_regressor, response, -J]`` and segments.

    Column ``9 + m i + l`` holds ``-J[:, i, l]`` (truth axis ``i``, shared parameter ``l``).
    Per-sample products are kept transposed (columns x samples): segment sums along the
    contiguous axis are several times faster.
    """

    def __init__(self, system: RegressionSystem, block_segments: int = 1) -> None:
        self.basis = system.basis
        columns = [system.regressor, system.truth_regressor, system.response]
        jac = system.truth_jacobian
        self.m = 0 if jac is None else int(jac.shape[2])
        #: (n,3,m) the shared parameters' regressors ``-J`` (contiguous, for ``G @ delta``).
        self.G = np.zeros((self.basis.shape[0], 3, 0))
        if jac is not None and self.m:
            self.G = np.ascontiguousarray(-jac)
            columns.append(self.G.reshape(jac.shape[0], -1))
        self.Z = np.concatenate(columns, 1)
        self.ZT = np.ascontiguousarray(self.Z.T)
        self.basis_T = np.ascontiguousarray(self.basis.T)
        self.starts = system.segment_start[:-1]
        self.counts = np.diff(system.segment_start)
        #: (K,) resampling block of each segment (:func:`jackknife_blocks`).
        self.block = jackknife_blocks(self.starts.size, block_segments)
        PT = self.basis.T
        n = PT.shape[1]
        products = [(PT[:, None, :] * PT[None, :, :]).reshape(-1, n)]
        products.append((PT[:, None, :] * self.ZT[None, :, :]).reshape(-1, n))
        self.products_T = np.concatenate(products, axis=0)
        self._weighted = np.empty_like(self.products_T)

    def shared(self, i: int) -> slice:
        """Columns of the shared parameters' regressors for truth axis ``i``."""
        return slice(9 + self.m * i, 9 + self.m * (i + 1))

    def moments(self, w: np.ndarray) -> _Moments:
        """Eliminate the nuisance (Frisch-Waugh-Lovell) with one pass of segment sums."""
        p1, c = self.basis.shape[1], self.Z.shape[1]
        np.multiply(self.products_T, w, out=self._weighted)
        sums = np.add.reduceat(self._weighted, self.starts, axis=1).T
        gram = sums[:, : p1 * p1].reshape(-1, p1, p1)
        cross = sums[:, p1 * p1 :].reshape(-1, p1, c)
        coef = _solve_segments(gram, cross)
        # rows p1*p1 .. p1*p1 + c of the weighted products are basis[:, 0] * Z * w, and the
        # first basis column is 1: the weighted columns themselves.
        weighted_Z = self._weighted[p1 * p1 : p1 * p1 + c]
        normal = weighted_Z @ self.Z - np.einsum("kpi,kpj->ij", cross, coef)
        return _Moments(normal=normal, coef=coef)

    def residual(self, mom: _Moments, xs: slice, D: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """(n,3) residual of the response on columns ``xs`` (and the shared ones), projected.

        Computed on the transposed (contiguous) columns: ``D @ X^T`` is one small matrix
        product instead of strided column arithmetic.
        """
        ZT = self.ZT
        raw = ZT[_Y] - D @ ZT[xs]
        coef = mom.coef[:, :, _Y] - mom.coef[:, :, xs] @ D.T
        if self.m:
            shared = ZT[9:].reshape(3, self.m, -1)
            raw -= np.einsum("l,iln->in", delta, shared)
            coef -= np.einsum("l,kpil->kpi", delta, mom.coef[:, :, 9:].reshape(*coef.shape, self.m))
        for k in range(self.basis.shape[1]):
            raw -= self.basis_T[k] * np.repeat(coef[:, k].T, self.counts, axis=1)
        return np.ascontiguousarray(raw.T)

    def segment_sums(self, values: np.ndarray) -> np.ndarray:
        """(K, ...) sums of per-sample ``values`` (n, ...) over each segment."""
        flat = np.ascontiguousarray(values.reshape(values.shape[0], -1).T)
        sums = np.add.reduceat(flat, self.starts, axis=1).T
        return np.asarray(sums.reshape(-1, *values.shape[1:]))


def effective_dof(shift_variance: np.ndarray) -> np.ndarray:
    """(p,) degrees of freedom of the block jackknife's variance of each parameter.

    The jackknife variance of a parameter is ``c u^T P u``: ``u_b`` the shift when block
    ``b`` is left out, ``P`` the centring. With the ``u_b`` independent, of variance
    ``v_b`` (``shift_variance[b]``: a working model of independent residuals of equal
    variance), Satterthwaite's approximation gives ``(tr PV)^2 / tr (PV)^2`` degrees of
    freedom (the cluster-robust ones of R. M. Bell, D. F. McCaffrey, Surv. Methodol. 28
    (2002) 169-181; G. W. Imbens, M. Kolesar, Rev. Econ. Stat. 98 (2016) 701-712):
    ``G - 1`` for ``G`` blocks of equal leverage, down to 1 where a single block carries
    the parameter's information (a head turn, the one tilt that excites a gravity column).

    Args:
        shift_variance: (G, p) variance of each block's deletion shift per parameter.

    Returns:
        (p,) degrees of freedom in ``[1, G - 1]`` (``G - 1`` where a parameter has no
        variance at all).
    """
    v = np.asarray(shift_variance, dtype=np.float64)
    G = v.shape[0]
    total, squares = v.sum(axis=0), (v**2).sum(axis=0)
    trace = total * (1.0 - 1.0 / G)
    trace_sq = squares * (1.0 - 1.0 / G) ** 2 + (total**2 - squares) / G**2
    dof = np.where(trace_sq > 0, trace**2 / np.where(trace_sq > 0, trace_sq, 1.0), G - 1.0)
    return np.asarray(np.clip(dof, 1.0, max(G - 1.0, 1.0)))


def small_sample_factor(dof: np.ndarray) -> np.ndarray:
    """(p,) variance factors ``(t_dof / z)^2`` at the +-2 SE level, per parameter.

    A jackknife variance with ``dof`` degrees of freedom (:func:`effective_dof`) makes
    ``(estimate - truth) / SE`` Student-t, not normal: with 6 degrees of freedom +-2 SE
    covers 89 % instead of 95.4 %. Scaling the variance by this factor makes +-2 SE cover
    95.4 % again (:func:`~helmetposer_data.groundtruth.intrinsics._pooling.t_factor`).
    """
    return np.array([t_factor(float(d)) for d in np.atleast_1d(dof)])


def jackknife_blocks(n_segments: int, block_segments: int) -> np.ndarray:
    """(K,) block of each segment: runs of ``block_segments`` consecutive segments.

    A last run shorter than half a block joins the one before it, so that no block is
    much smaller than the others (its leave-out would then say little).
    """
    size = max(1, int(block_segments))
    block = np.arange(n_segments) // size
    if n_segments and block[-1] > 0 and np.count_nonzero(block == block[-1]) * 2 < size:
        block[block == block[-1]] -= 1
    return np.asarray(block)


def _solve_segments(gram: np.ndarray, cross: np.ndarray) -> np.ndarray:
    """Per-segment ``gram^-1 cross``; pseudo-inverse where robust weights left too few samples.

    No ridge: the nuisance-projected normal matrix is a difference of large sums, and any
    regularisation error is amplified there (a constant truth column would look excited).
    """
    det = np.linalg.det(gram)
    ok = det > 1e-12 * np.prod(np.diagonal(gram, axis1=1, axis2=2), axis=1)
    coef = np.zeros_like(cross)
    coef[ok] = np.linalg.solve(gram[ok], cross[ok])
    if not ok.all():
        coef[~ok] = np.linalg.pinv(gram[~ok]) @ cross[~ok]
    return coef


def _joint_normal(
    problem: _Problem, normal: np.ndarray, xs: slice, free: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normal matrix and right-hand side of the free D elements and the shared parameters.

    Returns ``(A, b, index)``: ``index`` lists the free elements of ``D.ravel()`` in the
    order of A's first rows; the last ``m`` rows are the shared parameters.
    """
    index = np.flatnonzero(free)
    m = problem.m
    size = index.size + m
    A, b = np.zeros((size, size)), np.zeros(size)
    cols = np.arange(xs.start, xs.stop)
    for a, e in enumerate(index):
        i, j = divmod(int(e), 3)
        same_row = index // 3 == i
        A[a, : index.size][same_row] = normal[cols[j], cols[index[same_row] % 3]]
        b[a] = normal[cols[j], _Y.start + i]
        if m:
            A[a, index.size :] = normal[cols[j], problem.shared(i)]
    for i in range(3 if m else 0):
        shared = problem.shared(i)
        A[index.size :, index.size :] += normal[shared, shared]
        b[index.size :] += normal[shared, _Y.start + i]
    if m:
        A[index.size :, : index.size] = A[: index.size, index.size :].T
    return A, b, index


def _solve_joint(
    problem: _Problem, normal: np.ndarray, xs: slice, free: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least squares of the response on the free columns ``xs`` and the shared ones.

    With no shared parameter the rows decouple and each is solved alone (as before them).
    """
    D = np.zeros((3, 3))
    if not problem.m:
        N, rhs = normal[xs, xs], normal[xs, _Y]
        for i in range(3):
            f = free[3 * i : 3 * i + 3]
            if f.any():
                D[i, f] = np.linalg.lstsq(N[np.ix_(f, f)], rhs[f, i], rcond=1e-12)[0]
        return D, np.zeros(0)
    A, b, index = _joint_normal(problem, normal, xs, free)
    x = np.linalg.lstsq(A, b, rcond=1e-12)[0]
    D.ravel()[index] = x[: index.size]
    return D, x[index.size :]


def _weights(residual: np.ndarray, loss: Loss) -> np.ndarray:
    """Robust weights from the per-sample residual distance (axes scaled by their MAD)."""
    if loss == "none":
        return np.ones(residual.shape[0])
    scale = robust_std(residual, axis=0)
    scale = np.where(scale > 0, scale, np.finfo(float).tiny)
    with np.errstate(over="ignore"):  # an exact fit: every non-zero residual is an outlier
        d = np.sqrt(np.mean((residual / scale) ** 2, axis=1))
    if loss == "huber":
        return np.asarray(np.minimum(1.0, HUBER_C / np.maximum(d, 1e-300)))
    return np.where(d < TUKEY_C, (1.0 - (d / TUKEY_C) ** 2) ** 2, 0.0)


def _bread(problem: _Problem, mom: _Moments, xs: slice, free: np.ndarray) -> np.ndarray:
    """Inverse normal matrix of the free D elements (then the shared parameters)."""
    if not problem.m:
        index = np.flatnonzero(free)
        bread = np.zeros((9, 9))
        N = mom.normal[xs, xs]
        for i in range(3):
            f = free[3 * i : 3 * i + 3]
            if f.any():
                idx = 3 * i + np.flatnonzero(f)
                bread[np.ix_(idx, idx)] = np.linalg.pinv(N[np.ix_(f, f)], rcond=1e-12)
        return bread[np.ix_(index, index)]
    A, _, _ = _joint_normal(problem, mom.normal, xs, free)
    return np.linalg.pinv(A, rcond=1e-12)


def _sandwich(
    problem: _Problem,
    mom: _Moments,
    xs: slice,
    r: np.ndarray,
    w: np.ndarray,
    free: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Cluster-robust covariances (clusters: segments): (9,9) of D.ravel(), (m,m) of delta.

    ``r`` is W-orthogonal to the nuisance of each segment, so the raw regressors give the
    same scores as the projected ones. The covariance is the delete-one-segment jackknife
    (:func:`_jackknife`), not the plain sandwich.
    """
    X = problem.Z[:, xs]
    scores = problem.segment_sums((w[:, None, None] * r[:, :, None]) * X[:, None, :])
    scores = scores.reshape(scores.shape[0], 9)[:, free]
    if problem.m:
        shared = sum(
            problem.segment_sums((w * r[:, i])[:, None] * problem.Z[:, problem.shared(i)])
            for i in range(3)
        )
        scores = np.concatenate([scores, np.asarray(shared)], axis=1)
    joint = _jackknife(problem, mom, xs, free, scores, w)
    n_free = int(free.sum())
    cov = np.zeros((9, 9))
    cov[np.ix_(free, free)] = joint[:n_free, :n_free]
    return cov, joint[n_free:, n_free:]


def _jackknife(
    problem: _Problem,
    mom: _Moments,
    xs: slice,
    free: np.ndarray,
    scores: np.ndarray,
    w: np.ndarray,
) -> np.ndarray:
    """Delete-one-block jackknife covariance of (free D elements, shared parameters).

    Blocks are runs of consecutive segments (``problem.block``); each parameter's variance
    is scaled by :func:`small_sample_factor` of its own :func:`effective_dof`. The block
    count's ``G - 1`` took every block as equally informative: on 30 training twin
    recordings of 120 s the VN-100 gyro's z RMS was 1.09, 0.94 with the effective dof
    (``bench_intrinsics.py --coverage 30 --duration 120 --train [--block-count-dof]``).
    Per-segment deletion (blocks of one segment) took the segments as independent and
    covered the twin's truth too rarely (module docstring).

    With the robust weights fixed the fit is linear and the nuisance is per segment, so the
    normal matrix is a sum of per-segment parts ``A = sum A_k`` and leaving segment ``k``
    out moves the solution exactly by ``-(A - A_k)^-1 s_k`` (``s_k``: the segment's score).
    The plain cluster sandwich ``A^-1 (sum s_k s_k^T) A^-1`` uses ``A^-1`` for every
    segment; it is too small where a few segments carry most of the excitation (head turns,
    the rare tilts that excite a gravity column): on the twin (20 recordings of 120 s) it
    covered the truth within 2 SE for 72-95 % of the elements, RMS z 1.15-1.5. The
    jackknife ``(K-1)/K sum (d_k - mean d)(d_k - mean d)^T`` weights each segment by its
    own leverage (the cluster analogue of HC3).
    """
    A, _, _ = _joint_normal(problem, mom.normal, xs, free)
    Zp = problem.Z.copy()
    for k in range(problem.basis.shape[1]):
        Zp -= problem.basis[:, k, None] * np.repeat(mom.coef[:, k, :], problem.counts, axis=0)
    n_blocks = int(problem.block[-1]) + 1 if problem.block.size else 0
    block_scores = np.zeros((n_blocks, scores.shape[1]))
    np.add.at(block_scores, problem.block, scores)
    deltas = np.zeros_like(block_scores)
    shift_variance = np.zeros_like(block_scores)
    first = np.searchsorted(problem.block, np.arange(n_blocks + 1))
    starts = np.r_[problem.starts, Zp.shape[0]]
    for b in range(n_blocks):
        rows = slice(int(starts[first[b]]), int(starts[first[b + 1]]))
        part = Zp[rows]
        A_b, _, _ = _joint_normal(problem, part.T @ (w[rows, None] * part), xs, free)
        B_b, _, _ = _joint_normal(problem, part.T @ (w[rows, None] ** 2 * part), xs, free)
        inverse = np.linalg.pinv(A - A_b, rcond=1e-12)
        deltas[b] = -inverse @ block_scores[b]
        shift_variance[b] = np.einsum("ij,jk,ik->i", inverse, B_b, inverse)
    centred = deltas - deltas.mean(axis=0)
    cov = centred.T @ centred * ((n_blocks - 1) / max(n_blocks, 1))
    if n_blocks < 3:
        return np.asarray(cov)
    scale = np.sqrt(small_sample_factor(effective_dof(shift_variance)))
    return np.asarray(cov * np.outer(scale, scale))


def _standard_errors(
    problem: _Problem, mom: _Moments, xs: slice, w: np.ndarray, free: np.ndarray
) -> np.ndarray:
    """(9,) standard errors of the regression of the response on columns ``xs``."""
    D, delta = _solve_joint(problem, mom.normal, xs, free)
    cov, _ = _sandwich(problem, mom, xs, problem.residual(mom, xs, D, delta), w, free)
    return np.asarray(np.sqrt(np.clip(np.diag(cov), 0, None)))


def _alive(problem: _Problem, mom: _Moments, w: np.ndarray) -> np.ndarray:
    """(9,) False for the elements of regressor columns without any variation left.

    The projected columns are formed explicitly: the normal matrix's diagonal is a
    difference of large sums, too inexact to tell a constant column from a weak one.
    """
    X = problem.Z[:, :6].copy()
    for k in range(problem.basis.shape[1]):
        X -= problem.basis[:, k, None] * np.repeat(mom.coef[:, k, :6], problem.counts, axis=0)
    energy = (w[:, None] * X**2).sum(0)
    energy = np.minimum(energy[_XM], energy[_XT])
    return np.tile(energy > 1e-12 * max(float(energy.max()), 1e-300), 3)


def _hold_pass(problem: _Problem, w: np.ndarray, free: np.ndarray, limit: float) -> np.ndarray:
    """Hold elements one at a time (the worst of each row first) until all are excited.

    The standard error checked is the worse of the two regressions: truth on measurement
    (the estimator) and measurement on truth (whose regressor is the truth: a column that
    varies only by the measurement's noise is caught there).
    """
    mom = problem.moments(w)
    free = free & _alive(problem, mom, w)
    for _ in range(9):
        se = np.maximum(
            _standard_errors(problem, mom, _XM, w, free),
            _standard_errors(problem, mom, _XT, w, free),
        )
        over = free & (se > limit)
        if not over.any():
            break
        for i in range(3):
            row = slice(3 * i, 3 * i + 3)
            if over[row].any():
                free[3 * i + int(np.argmax(np.where(free[row], se[row], -1.0)))] = False
    return free


def _irls(
    problem: _Problem, w: np.ndarray, free: np.ndarray, loss: Loss, D: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Iteratively re-weighted least squares from D; returns (D, delta, weights)."""
    delta = np.zeros(problem.m)
    for _ in range(MAX_ITERATIONS):
        mom = problem.moments(w)
        D_new, delta = _solve_joint(problem, mom.normal, _XM, free)
        w = _weights(problem.residual(mom, _XM, D_new, delta), loss)
        change = float(np.max(np.abs(D_new - D)))
        D = D_new
        if loss == "none" or change < TOLERANCE:
            break
    return D, delta, w


def robust_fit(system: RegressionSystem, loss: Loss, limit: float, block_segments: int = 1) -> _Fit:
    """Robust fit of D (and the shared parameters) with excitation holds.

    The fit is repeated after each change of the holds; ``block_segments`` consecutive
    segments form one block of the jackknife (:func:`jackknife_blocks`).
    """
    problem = _Problem(system, block_segments)
    D = np.zeros((3, 3))
    ones = np.ones(problem.Z.shape[0])
    start = problem.moments(ones)
    free = _alive(problem, start, ones)
    w = _weights(problem.residual(start, _XM, D, np.zeros(problem.m)), loss)  # E small: start 0
    for _ in range(_HOLD_ROUNDS):
        D, _, w = _irls(problem, w, free, loss, D * free.reshape(3, 3))
        new_free = _hold_pass(problem, w, free, limit)
        if (new_free == free).all():
            break
        free = new_free
    else:
        D, _, w = _irls(problem, w, free, loss, D * free.reshape(3, 3))
    mom = problem.moments(w)
    D, delta = _solve_joint(problem, mom.normal, _XM, free)
    cov, cov_delta = _sandwich(problem, mom, _XM, problem.residual(mom, _XM, D, delta), w, free)
    return _Fit(D=D, cov_d=cov, free=free, weights=w, delta=delta, cov_delta=cov_delta)


def to_intrinsics(
    D: np.ndarray, cov_d: np.ndarray, free: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """E = (I + D)^-1 - I and its covariance (first order); held elements exactly 0."""
    A_inv = np.linalg.inv(np.eye(3) + D)
    E = A_inv - np.eye(3)
    J = -np.kron(A_inv, A_inv.T)  # d vec_r(A^-1) = -(A^-1 kron A^-T) d vec_r(A)
    cov = J @ cov_d @ J.T
    held = ~free
    E = np.where(free.reshape(3, 3), E, 0.0)
    cov[held, :] = 0.0
    cov[:, held] = 0.0
    return E, cov


def residual_rms(residual: np.ndarray, system: RegressionSystem, inlier: np.ndarray) -> np.ndarray:
    """(3,) RMS over the inlier rows of the residual minus its per-segment mean."""
    seg, r = system.segment[inlier], residual[inlier]
    if not seg.size:
        return np.full(3, math.nan)
    count = np.bincount(seg, minlength=system.n_segments)
    sums = np.stack([np.bincount(seg, r[:, j], system.n_segments) for j in range(3)], 1)
    mean = sums / np.maximum(count, 1)[:, None]
    return np.asarray(np.sqrt(np.mean((r - mean[seg]) ** 2, axis=0)))
