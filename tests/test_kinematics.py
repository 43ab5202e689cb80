"""Kinematics: J(eta), its inverse and derivative, the T(theta) singularity, angle wrapping."""
import math

import numpy as np
import pytest

from controller.vehicle.kinematics import (KinematicSingularityError, jacobian, jacobian_dot,
                                           jacobian_inverse, rotation_zyx, transform_zyx, wrap_angle)

rng = np.random.default_rng(7)
ANGLES = [tuple(a) for a in rng.uniform([-math.pi, -1.4, -math.pi], [math.pi, 1.4, math.pi], (25, 3))]


@pytest.mark.parametrize("phi,theta,psi", ANGLES)
def test_rotation_is_orthonormal(phi, theta, psi):
    R = jacobian([0, 0, 0, phi, theta, psi])[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)


def test_rotation_matches_elementary_rotations():
    phi, theta, psi = 0.3, -0.7, 2.1
    c, s = math.cos, math.sin
    Rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    Ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    Rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    np.testing.assert_allclose(rotation_zyx(phi, theta, psi), Rz @ Ry @ Rx, atol=1e-15)


@pytest.mark.parametrize("phi,theta,psi", ANGLES[:10])
def test_jacobian_inverse_is_inverse(phi, theta, psi):
    eta = [1, 2, 3, phi, theta, psi]
    np.testing.assert_allclose(jacobian_inverse(eta) @ jacobian(eta), np.eye(6), atol=1e-12)


def test_euler_rates_from_body_rates():
    # A pure body yaw rate at zero roll and pitch is a pure psi rate.
    T = transform_zyx(0.0, 0.0)
    np.testing.assert_allclose(T @ [0, 0, 0.2], [0, 0, 0.2])
    # At roll 90 deg, a body pitch rate q turns into heading change (psi_dot = sin(phi)/cos(theta) q).
    T = transform_zyx(math.pi / 2, 0.0)
    np.testing.assert_allclose(T @ [0, 0.1, 0], [0, 0, 0.1], atol=1e-15)


@pytest.mark.parametrize("theta", [math.pi / 2, -math.pi / 2, math.pi / 2 + 1e-9])
def test_singularity_is_reported(theta):
    with pytest.raises(KinematicSingularityError, match="singular at theta"):
        transform_zyx(0.1, theta)
    with pytest.raises(KinematicSingularityError):
        jacobian([0, 0, 0, 0.0, theta, 0.0])
    with pytest.raises(KinematicSingularityError):
        jacobian_inverse([0, 0, 0, 0.0, theta, 0.0])


def test_jacobian_dot_matches_finite_differences():
    rng_local = np.random.default_rng(3)
    for _ in range(20):
        eta = np.r_[rng_local.normal(size=3), rng_local.uniform(-1, 1, 3)]
        nu = rng_local.normal(size=6) * 0.5
        Jd = jacobian_dot(eta, nu)
        h = 1e-6
        eta_dot = jacobian(eta) @ nu
        fd = (jacobian(eta + h * eta_dot) - jacobian(eta - h * eta_dot)) / (2 * h)
        np.testing.assert_allclose(Jd, fd, atol=1e-7)


@pytest.mark.parametrize("a,expected", [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi),
                                         (3 * math.pi / 2, -math.pi / 2), (7.0, 7.0 - 2 * math.pi),
                                         (-20.0, -20.0 + 6 * math.pi)])
def test_wrap_angle(a, expected):
    assert wrap_angle(a) == pytest.approx(expected, abs=1e-12)
    assert -math.pi < wrap_angle(a) <= math.pi
