"""Element matrices and link assembly against the textbook closed forms."""
import numpy as np
import pytest

from flexarm_ocp.model import fem


@pytest.mark.parametrize("l", [0.25, 1.0, 1.7])
def test_element_matrices_closed_forms(l):
    M = l / 420 * np.array([[156, 22 * l, 54, -13 * l], [22 * l, 4 * l**2, 13 * l, -3 * l**2],
                            [54, 13 * l, 156, -22 * l], [-13 * l, -3 * l**2, -22 * l, 4 * l**2]])
    K = 1 / l**3 * np.array([[12, 6 * l, -12, 6 * l], [6 * l, 4 * l**2, -6 * l, 2 * l**2],
                             [-12, -6 * l, 12, -6 * l], [6 * l, 2 * l**2, -6 * l, 4 * l**2]])
    G = 1 / (30 * l) * np.array([[36, 3 * l, -36, 3 * l], [3 * l, 4 * l**2, -3 * l, -l**2],
                                 [-36, -3 * l, 36, -3 * l], [3 * l, -l**2, -3 * l, 4 * l**2]])
    np.testing.assert_allclose(fem.element_mass(l), M, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(fem.element_stiffness(l), K, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(fem.element_geometric(l), G, rtol=1e-13, atol=1e-14)


def test_shape_functions_nodal_values_and_derivatives():
    l = 0.7
    phi, dphi, ddphi = fem.shape_functions([0.0, l], l)
    np.testing.assert_allclose(phi, [[1, 0, 0, 0], [0, 0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(dphi, [[0, 1, 0, 0], [0, 0, 0, 1]], atol=1e-15)
    # derivatives agree with central differences
    x, h = np.array([0.31]), 1e-6
    p1, d1, _ = fem.shape_functions(x + h, l)
    p0, d0, _ = fem.shape_functions(x - h, l)
    _, d, dd = fem.shape_functions(x, l)
    np.testing.assert_allclose((p1 - p0) / (2 * h), d, rtol=1e-8)
    np.testing.assert_allclose((d1 - d0) / (2 * h), dd, rtol=1e-7)


def test_link_integrals_of_rigid_and_polynomial_fields():
    """Exact integrals: a field the cubic elements represent exactly is integrated exactly."""
    L, rho, n = 1.3, 2.0, 3
    lm = fem.link_matrices(L, rho, 5.0, n)
    nodes = np.linspace(0, L, n + 1)[1:]
    # w(X) = X² (w' = 2X) is representable by cubics and satisfies the clamp w(0) = w'(0) = 0
    w = np.ravel(np.column_stack([nodes**2, 2 * nodes]))
    assert np.isclose(lm.a @ w, rho * L**3 / 3, rtol=1e-13)
    assert np.isclose(lm.b @ w, rho * L**4 / 4, rtol=1e-13)
    assert np.isclose(w @ lm.M @ w, rho * L**5 / 5, rtol=1e-13)
    assert np.isclose(w @ lm.K @ w, 5.0 * 4 * L, rtol=1e-12)       # EI ∫ (w'')² = EI 4 L
    assert np.isclose(w @ lm.G @ w, 4 * L**3 / 3, rtol=1e-13)      # ∫ (w')² = 4 L³/3
    N, dN = lm.interpolation([0.0, 0.4, L])
    np.testing.assert_allclose(N @ w, [0.0, 0.16, L**2], atol=1e-14)
    np.testing.assert_allclose(dN @ w, [0.0, 0.8, 2 * L], atol=1e-13)
    assert lm.mass == rho * L and lm.second_moment == pytest.approx(rho * L**3 / 3)
