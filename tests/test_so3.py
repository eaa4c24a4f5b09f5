import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from helmetposer_data import so3


def _wxyz(r: Rotation) -> np.ndarray:
    q = r.as_quat()
    return so3.canonical_sign(q[..., [3, 0, 1, 2]])


@pytest.fixture
def rotations() -> Rotation:
    rng = np.random.default_rng(0)
    extra = Rotation.from_rotvec(
        [[0, 0, 0], [1e-9, 0, 0], [np.pi, 0, 0], [0, np.pi - 1e-7, 0], [0, 0, -np.pi + 1e-3]]
    )
    return Rotation.concatenate([Rotation.random(200, random_state=rng), extra])


def test_quat_matrix_round_trip_matches_scipy(rotations):
    q = _wxyz(rotations)
    np.testing.assert_allclose(so3.quat_to_matrix(q), rotations.as_matrix(), atol=1e-12)
    back = so3.matrix_to_quat(rotations.as_matrix())
    # near pi the sign is ambiguous only when w == 0: compare rotations, not signs
    np.testing.assert_allclose(so3.quat_to_matrix(back), rotations.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=1)), 1.0, atol=1e-12)


def test_exp_log_match_scipy(rotations):
    rv = rotations.as_rotvec()
    np.testing.assert_allclose(so3.exp(rv), rotations.as_matrix(), atol=1e-12)
    logged = so3.log(rotations.as_matrix())
    np.testing.assert_allclose(so3.exp(logged), rotations.as_matrix(), atol=1e-12)
    inside = np.linalg.norm(rv, axis=1) < np.pi - 1e-2
    np.testing.assert_allclose(logged[inside], rv[inside], atol=1e-10)


def test_quat_to_rotvec_matches_scipy_for_either_sign(rotations):
    rv = rotations.as_rotvec()
    q = np.roll(rotations.as_quat(), 1, axis=1)  # scipy is scalar-last
    inside = np.linalg.norm(rv, axis=1) < np.pi - 1e-2
    for sign in (1.0, -1.0):
        got = so3.quat_to_rotvec(sign * q)
        np.testing.assert_allclose(got[inside], rv[inside], atol=1e-10)
        assert (np.linalg.norm(got, axis=1) <= np.pi + 1e-12).all()


def test_rotvec_to_quat_and_product_match_scipy(rotations):
    rv = rotations.as_rotvec()
    np.testing.assert_allclose(
        so3.quat_to_matrix(so3.rotvec_to_quat(rv)), rotations.as_matrix(), atol=1e-12
    )
    a, b = rotations[:100], rotations[100:200]
    prod = so3.quat_multiply(_wxyz(a), _wxyz(b))
    np.testing.assert_allclose(so3.quat_to_matrix(prod), (a * b).as_matrix(), atol=1e-12)
    v = np.random.default_rng(1).normal(size=(100, 3))
    np.testing.assert_allclose(so3.quat_rotate(_wxyz(a), v), a.apply(v), atol=1e-12)
    np.testing.assert_allclose(
        so3.quat_to_matrix(so3.quat_conjugate(_wxyz(a))), a.inv().as_matrix(), atol=1e-12
    )


def test_right_jacobian_by_finite_differences():
    rng = np.random.default_rng(2)
    for phi in [rng.normal(size=3), np.zeros(3), np.array([1e-8, 0, 0])]:
        J = so3.right_jacobian(phi)
        eps = 1e-6
        num = np.empty((3, 3))
        for i in range(3):
            d = np.zeros(3)
            d[i] = eps
            delta = so3.exp(phi).T @ so3.exp(phi + d)
            num[:, i] = so3.log(delta) / eps
        np.testing.assert_allclose(J, num, atol=1e-6)


def test_euler_and_skew_and_signs():
    rng = np.random.default_rng(3)
    yaw, pitch, roll = rng.uniform(-3, 3, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-3, 3, 50)
    ref = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1))
    np.testing.assert_allclose(
        so3.euler_zyx_to_matrix(yaw, pitch, roll), ref.as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(
        so3.quat_to_matrix(so3.euler_zyx_to_quat(yaw, pitch, roll)), ref.as_matrix(), atol=1e-12
    )
    a, b = rng.normal(size=(2, 10, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", so3.skew(a), b), np.cross(a, b))
    smooth = _wxyz(Rotation.from_rotvec(np.linspace([0, 0, 0], [0, 0, 6.0], 40)))
    flipped = smooth * np.where(rng.random(40) < 0.5, -1.0, 1.0)[:, None]
    cont = so3.continuous_sign(flipped)
    assert np.all(np.sum(cont[1:] * cont[:-1], axis=1) > 0)
    np.testing.assert_allclose(np.abs(np.sum(cont * smooth, axis=1)), 1.0, atol=1e-12)
    assert np.isnan(so3.matrix_to_quat(np.full((3, 3), np.nan))).all()


def test_exp_coefficients_keep_their_digits_at_small_angles():
    from fractions import Fraction

    from helmetposer_data.so3 import _exp_coefficients

    for theta in [1e-7, 3e-6, 1e-5, 1e-4, 5e-3, 9.9e-3, 1.01e-2, 0.3]:
        a, b, c = _exp_coefficients(np.array([theta, 0.0, 0.0]))
        # exact series in rationals (converges fast for |theta| < 1)
        t = Fraction(theta)
        terms = range(12)
        fact = [1]
        for k in range(1, 40):
            fact.append(fact[-1] * k)
        a_ref = sum((-1) ** k * t ** (2 * k) / fact[2 * k + 1] for k in terms)
        b_ref = sum((-1) ** k * t ** (2 * k) / fact[2 * k + 2] for k in terms)
        c_ref = sum((-1) ** k * t ** (2 * k) / fact[2 * k + 3] for k in terms)
        assert float(a) == pytest.approx(float(a_ref), rel=1e-14)
        assert float(b) == pytest.approx(float(b_ref), rel=1e-14)
        assert float(c) == pytest.approx(float(c_ref), rel=1e-13)
