import numpy as np
import pytest

from monge.core.shape import shape_functions
from monge.core.transport import (
    compose,
    deformation_gradient,
    determinant,
    interpolate,
    map_points,
    push_area,
    push_deformation,
    push_line,
    push_volume,
    scatter,
    scatter_gradient,
)


@pytest.fixture(scope="module")
def cloud():
    g = np.linspace(0, 1, 9)
    nodes = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    pts = 0.3 + 0.4 * np.random.default_rng(0).random((40, 3))
    return nodes, pts, shape_functions(pts, nodes, h=1 / 8)


def rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("A", [rotation(0.7), 1.3 * np.eye(3),
                               np.array([[1.1, 0.2, 0.0], [0.0, 0.9, 0.3], [0.1, 0.0, 1.05]])])
def test_affine_map_is_exact(cloud, A):
    nodes, pts, sf = cloud
    c = np.array([0.1, -0.2, 0.05])
    u = nodes @ A.T + c - nodes
    np.testing.assert_allclose(map_points(sf, pts, u), pts @ A.T + c, atol=1e-9)
    dF = deformation_gradient(sf, u)
    np.testing.assert_allclose(dF, np.broadcast_to(A, dF.shape), atol=1e-8)
    V = np.full(len(pts), 0.01)
    np.testing.assert_allclose(push_volume(V, dF), 0.01 * np.linalg.det(A), rtol=1e-8)
    xi = np.random.default_rng(1).standard_normal((len(pts), 3))
    np.testing.assert_allclose(push_line(xi, dF), xi @ A.T, atol=1e-8)
    area = np.random.default_rng(2).standard_normal((len(pts), 3))
    cof = np.linalg.det(A) * np.linalg.inv(A).T
    np.testing.assert_allclose(push_area(area, dF), area @ cof.T, atol=1e-8)
    F = np.broadcast_to(np.eye(3), dF.shape).copy()
    np.testing.assert_allclose(push_deformation(F, dF), dF)


def test_area_push_forward_preserves_surface_orientation_under_rotation(cloud):
    nodes, pts, sf = cloud
    R = rotation(1.1)
    dF = deformation_gradient(sf, nodes @ R.T - nodes)
    A = np.tile([0.0, 0.0, 1.0], (len(pts), 1)) + np.tile([1.0, 0.0, 0.0], (len(pts), 1))
    out = push_area(A, dF)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), np.linalg.norm(A, axis=1), rtol=1e-8)
    np.testing.assert_allclose(out, A @ R.T, atol=1e-8)


def test_scatter_is_the_transpose_of_interpolate(cloud):
    nodes, pts, sf = cloud
    rng = np.random.default_rng(3)
    f, w = rng.random(len(nodes)), rng.random(len(pts))
    assert w @ interpolate(sf, f) == pytest.approx(scatter(sf, w) @ f, rel=1e-12)
    g = scatter_gradient(sf, w)
    M = np.zeros((len(pts), len(nodes), 3))
    for p in range(len(pts)):
        for j in range(sf.indptr[p], sf.indptr[p + 1]):
            M[p, sf.indices[j]] = sf.gradients[j]
    np.testing.assert_allclose(g, np.einsum("p,pak->ak", w, M), atol=1e-12)


def test_compose_is_the_stacked_product_to_round_off():
    # Each entry is a sum of d products, so it may differ from numpy's (BLAS) only by d
    # roundings of the terms' magnitudes.
    rng = np.random.default_rng(5)
    for d in (1, 2, 3):
        A, B = rng.standard_normal((30, d, d)), rng.standard_normal((30, d, d))
        bound = d * np.finfo(float).eps * np.matmul(np.abs(A), np.abs(B))
        assert np.all(np.abs(compose(A, B) - np.matmul(A, B)) <= bound)
    # the push-forward of a deformation gradient by an affine step is the step's product
    R = rotation(0.3)
    F = np.broadcast_to(np.diag([1.2, 0.9, 1.1]), (4, 3, 3))
    np.testing.assert_allclose(compose(np.broadcast_to(R, (4, 3, 3)), F),
                               np.broadcast_to(R @ F[0], (4, 3, 3)), rtol=0,
                               atol=4 * np.finfo(float).eps)


def test_determinant_matches_numpy():
    F = np.random.default_rng(4).standard_normal((20, 3, 3))
    np.testing.assert_allclose(determinant(F), np.linalg.det(F), rtol=1e-12)
    F2 = F[:, :2, :2].copy()
    np.testing.assert_allclose(determinant(F2), np.linalg.det(F2), rtol=1e-12)
