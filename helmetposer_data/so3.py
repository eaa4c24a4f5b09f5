"""Every rotation helper of the package, one implementation each (numpy only, vectorized).

Conventions (the package's, see the README data card): quaternions are Hamilton, **scalar
first** (``q_wxyz``), and a rotation matrix ``R_AB`` maps vectors of frame ``B`` into frame
``A``. Every function broadcasts over leading axes. Tests compare each function with
``scipy.spatial.transform.Rotation`` (``tests/test_so3.py``); scipy itself is not imported
here, so code that reads prepared files stays light.

Example:
    >>> import numpy as np
    >>> from helmetposer_data import so3
    >>> R = so3.exp(np.array([0.0, 0.0, np.pi / 2]))
    >>> np.round(R @ [1.0, 0.0, 0.0], 12).tolist()
    [0.0, 1.0, 0.0]
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "canonical_sign",
    "continuous_sign",
    "euler_zyx_to_matrix",
    "euler_zyx_to_quat",
    "exp",
    "exp_and_right_jacobian",
    "log",
    "matrix_to_quat",
    "quat_conjugate",
    "quat_multiply",
    "quat_rotate",
    "quat_to_matrix",
    "quat_to_rotvec",
    "right_jacobian",
    "rotvec_to_quat",
    "skew",
]

#: Below this angle [rad] the series expansions replace the closed forms.
SMALL_ANGLE = 1e-6
#: Below this angle [rad] ``(t - sin t)/t^3`` (the right Jacobian) uses its Taylor series.
SERIES_ANGLE = 1e-2


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices: ``skew(a) @ b == cross(a, b)``.

    Args:
        v: (..., 3) vectors.

    Returns:
        (..., 3, 3) skew-symmetric matrices.
    """
    v = np.asarray(v, dtype=np.float64)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def _exp_coefficients(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``sin(t)/t``, ``(1 - cos t)/t^2`` and ``(t - sin t)/t^3``, accurate at every angle.

    ``(1 - cos t)/t^2`` is computed as ``sinc(t/2)^2 / 2`` (no cancellation); ``(t - sin t)/t^3``
    cancels badly for small angles, so below :data:`SERIES_ANGLE` its Taylor series is used
    (truncation below 1e-17 there).
    """
    theta2 = np.einsum("...i,...i->...", phi, phi)
    theta = np.sqrt(theta2)
    tiny = theta < SMALL_ANGLE
    safe = np.where(tiny, 1.0, theta)
    a = np.where(tiny, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    half = np.where(tiny, 1.0, np.sin(0.5 * safe) / (0.5 * safe))
    b = np.where(tiny, 0.5 - theta2 / 24.0, 0.5 * half * half)
    small = theta < SERIES_ANGLE
    safe = np.where(small, 1.0, theta)
    c = np.where(
        small,
        1.0 / 6.0 - theta2 / 120.0 + theta2 * theta2 / 5040.0,
        (safe - np.sin(safe)) / safe**3,
    )
    return a, b, c


def exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrices of rotation vectors (Rodrigues): ``Exp(phi)``.

    Args:
        phi: (..., 3) rotation vectors [rad].

    Returns:
        (..., 3, 3) rotation matrices.
    """
    phi = np.asarray(phi, dtype=np.float64)
    a, b, _ = _exp_coefficients(phi)
    k = skew(phi)
    return np.asarray(np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k))


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """Right Jacobian of SO(3): ``Exp(phi + d) ~ Exp(phi) Exp(J_r(phi) d)``.

    Args:
        phi: (..., 3) rotation vectors [rad].

    Returns:
        (..., 3, 3) right Jacobians.
    """
    phi = np.asarray(phi, dtype=np.float64)
    _, b, c = _exp_coefficients(phi)
    k = skew(phi)
    return np.asarray(np.eye(3) - b[..., None, None] * k + c[..., None, None] * (k @ k))


def exp_and_right_jacobian(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(exp(phi), right_jacobian(phi))`` with the coefficients and ``[phi]x^2`` computed once.

    The same operations as the two functions, so the same numbers, bit for bit.

    Args:
        phi: (..., 3) rotation vectors [rad].

    Returns:
        (..., 3, 3) rotation matrices and (..., 3, 3) right Jacobians.
    """
    phi = np.asarray(phi, dtype=np.float64)
    a, b, c = _exp_coefficients(phi)
    k = skew(phi)
    kk = k @ k
    b = b[..., None, None]
    eye = np.eye(3)
    # R = eye + a k + b kk and Jr = eye - b k + c kk, the same operations in the same order
    # (an addition with the identity commutes exactly) into two buffers and one scratch.
    R = np.multiply(a[..., None, None], k)
    R += eye
    scratch = np.multiply(b, kk)
    R += scratch
    Jr = np.multiply(b, k)
    np.subtract(eye, Jr, out=Jr)
    np.multiply(c[..., None, None], kk, out=scratch)
    Jr += scratch
    return R, Jr


def quat_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices of scalar-first quaternions (normalised first).

    Args:
        q_wxyz: (..., 4) quaternions.

    Returns:
        (..., 3, 3) rotation matrices.
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def matrix_to_quat(matrix: np.ndarray) -> np.ndarray:
    """Unit scalar-first quaternions of rotation matrices, with ``w >= 0``.

    Shepperd's method, branch chosen per matrix for accuracy. Non-finite matrices give NaN.

    Args:
        matrix: (..., 3, 3) rotation matrices.

    Returns:
        (..., 4) quaternions.
    """
    m = np.asarray(matrix, dtype=np.float64)
    lead = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    finite: np.ndarray = np.asarray(np.isfinite(m).all(axis=(1, 2)))
    m = np.where(finite[:, None, None], m, np.eye(3))
    trace = np.trace(m, axis1=1, axis2=2)
    diag = np.stack([trace, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    branch = np.argmax(diag, axis=1)
    q = np.empty((m.shape[0], 4))
    # Each branch computes 4x its largest component first, then the others from it.
    candidates = np.stack(
        [
            np.stack(
                [
                    1 + trace,
                    m[:, 2, 1] - m[:, 1, 2],
                    m[:, 0, 2] - m[:, 2, 0],
                    m[:, 1, 0] - m[:, 0, 1],
                ],
                axis=1,
            ),
            np.stack(
                [
                    m[:, 2, 1] - m[:, 1, 2],
                    1 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2],
                    m[:, 0, 1] + m[:, 1, 0],
                    m[:, 0, 2] + m[:, 2, 0],
                ],
                axis=1,
            ),
            np.stack(
                [
                    m[:, 0, 2] - m[:, 2, 0],
                    m[:, 0, 1] + m[:, 1, 0],
                    1 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2],
                    m[:, 1, 2] + m[:, 2, 1],
                ],
                axis=1,
            ),
            np.stack(
                [
                    m[:, 1, 0] - m[:, 0, 1],
                    m[:, 0, 2] + m[:, 2, 0],
                    m[:, 1, 2] + m[:, 2, 1],
                    1 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2],
                ],
                axis=1,
            ),
        ],
        axis=1,
    )
    q = candidates[np.arange(m.shape[0]), branch]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q = canonical_sign(q)
    q[~finite] = np.nan
    return q.reshape(*lead, 4)


def canonical_sign(q_wxyz: np.ndarray) -> np.ndarray:
    """The same rotations with ``w >= 0`` (a copy).

    Args:
        q_wxyz: (..., 4) quaternions.

    Returns:
        (..., 4) quaternions.
    """
    q = np.array(q_wxyz, dtype=np.float64)
    return np.where(q[..., :1] < 0, -q, q)


def continuous_sign(q_wxyz: np.ndarray) -> np.ndarray:
    """Flip signs so that consecutive quaternions lie in the same hemisphere.

    Args:
        q_wxyz: (N, 4) quaternions in time order.

    Returns:
        (N, 4) quaternions of the same rotations, sign-continuous.
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    flips = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0
    sign = np.concatenate([[1.0], np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)])
    return np.asarray(q * sign[:, None])


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a (x) b`` of scalar-first quaternions.

    Args:
        a: (..., 4) quaternions.
        b: (..., 4) quaternions (broadcast against ``a``).

    Returns:
        (..., 4) products; ``quat_to_matrix(a (x) b) == quat_to_matrix(a) @ quat_to_matrix(b)``.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    # Contiguous components (a column of an (N, 4) array is strided), written in place:
    # the same products and sums as the formula, in the same order.
    w1, x1, y1, z1 = (np.ascontiguousarray(a[..., i]) for i in range(4))
    w2, x2, y2, z2 = (np.ascontiguousarray(b[..., i]) for i in range(4))
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    out[..., 1] = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    out[..., 2] = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    out[..., 3] = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    return out


def quat_conjugate(q_wxyz: np.ndarray) -> np.ndarray:
    """Conjugates (inverse rotations of unit quaternions).

    Args:
        q_wxyz: (..., 4) quaternions.

    Returns:
        (..., 4) conjugates.
    """
    q = np.array(q_wxyz, dtype=np.float64)
    q[..., 1:] *= -1.0
    return q


def quat_rotate(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors by unit quaternions: ``R(q) v``.

    Args:
        q_wxyz: (..., 4) unit quaternions.
        v: (..., 3) vectors (broadcast against ``q_wxyz``).

    Returns:
        (..., 3) rotated vectors.
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def rotvec_to_quat(rotvec: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternions of rotation vectors.

    Args:
        rotvec: (..., 3) rotation vectors [rad].

    Returns:
        (..., 4) quaternions.
    """
    rv = np.asarray(rotvec, dtype=np.float64)
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    half = 0.5 * angle
    small = angle < SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)
    return np.concatenate([np.cos(half), rv * scale], axis=-1)


def quat_to_rotvec(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation vectors of unit quaternions (either sign), angle in [0, pi]; NaN if non-finite.

    ``2 atan2(|v|, w)`` of the quaternion with ``w >= 0``: accurate near 0 and near pi.

    Args:
        q_wxyz: (..., 4) unit quaternions.

    Returns:
        (..., 3) rotation vectors [rad].
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    q = np.where(q[..., :1] < 0, -q, q)
    w = q[..., :1]
    v = q[..., 1:]
    norm_v = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(norm_v, w)
    small = norm_v < SMALL_ANGLE
    scale = np.where(small, 2.0 / np.where(w == 0, 1.0, w), angle / np.where(small, 1.0, norm_v))
    return np.asarray(v * scale)


def log(matrix: np.ndarray) -> np.ndarray:
    """Rotation vectors of rotation matrices: ``Log(R)``, angle in [0, pi]; NaN if non-finite.

    Computed through the quaternion (:func:`quat_to_rotvec`), accurate near 0 and near pi.

    Args:
        matrix: (..., 3, 3) rotation matrices.

    Returns:
        (..., 3) rotation vectors [rad].
    """
    return quat_to_rotvec(matrix_to_quat(matrix))


def euler_zyx_to_matrix(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Rotation matrices ``Rz(yaw) Ry(pitch) Rx(roll)`` (intrinsic z-y'-x'').

    Args:
        yaw: (...) angles about z [rad].
        pitch: (...) angles about the new y [rad].
        roll: (...) angles about the new x [rad].

    Returns:
        (..., 3, 3) rotation matrices.
    """
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty((*np.shape(yaw), 3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def euler_zyx_to_quat(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Scalar-first quaternions of ``Rz(yaw) Ry(pitch) Rx(roll)``.

    Args:
        yaw: (...) angles about z [rad].
        pitch: (...) angles about the new y [rad].
        roll: (...) angles about the new x [rad].

    Returns:
        (..., 4) quaternions.
    """
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    return np.stack(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ],
        axis=-1,
    )
