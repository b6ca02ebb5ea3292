"""Functional maps with orientation operators (rmvm.fmaps): known answers and invariants."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import bumpy_ellipsoid

from rmvm.fmaps import (
    descriptor_map,
    face_gradients,
    orientation_operators,
    pair_descriptors,
)
from rmvm.mesh import Mesh
from rmvm.spectrum import Spectrum, compute_spectrum, normalized_vertices

K = 12


@pytest.fixture(scope="module")
def shape() -> tuple[Mesh, Spectrum]:
    mesh = bumpy_ellipsoid(subdivisions=3, seed=2)
    return mesh, compute_spectrum(mesh, n_eigs=30)


def _rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_the_gradient_of_a_linear_function_is_its_tangential_part_in_either_winding(
        shape: tuple[Mesh, Spectrum]) -> None:
    mesh, _ = shape
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64)
    a = np.array([[0.3, -1.2, 0.7], [1.0, 0.0, 0.0]]).T  # two linear functions x -> a . x
    grad = face_gradients(v, f, v @ a)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    expected = a[None] - n[:, :, None] * np.einsum("tc,cm->tm", n, a)[:, None, :]
    np.testing.assert_allclose(grad, expected, atol=1e-10)
    np.testing.assert_allclose(face_gradients(v, f[:, ::-1], v @ a), expected, atol=1e-10)


def test_operators_are_negated_by_a_reflection_and_kept_by_a_rotation(
        shape: tuple[Mesh, Spectrum]) -> None:
    mesh, spec = shape
    v, f = normalized_vertices(mesh), np.asarray(mesh.faces, dtype=np.int64)
    basis = spec.eigenvectors[:, :K]
    desc = pair_descriptors(spec, spec)[0][:, ::20]
    x = orientation_operators(v, f, basis, desc)
    assert x.shape == (desc.shape[1], K, K)
    assert np.abs(x).max() > 1e-3  # not trivially zero
    moved = v @ _rotation(3).T + [0.5, -2.0, 1.0]
    np.testing.assert_allclose(orientation_operators(moved, f, basis, desc), x, atol=1e-10)
    mirrored = v * [-1.0, 1.0, 1.0]
    np.testing.assert_allclose(orientation_operators(mirrored, f, basis, desc), -x, atol=1e-10)
    # the winding of the faces does not matter: normals are made outward
    np.testing.assert_allclose(orientation_operators(v, f[:, ::-1], basis, desc), x,
                               atol=1e-10)


def test_a_mesh_maps_onto_itself_by_the_identity_and_onto_its_mirror_only_when_reversed(
        shape: tuple[Mesh, Spectrum]) -> None:
    mesh, spec = shape
    v, f = normalized_vertices(mesh), np.asarray(mesh.faces, dtype=np.int64)
    basis = spec.eigenvectors[:, :K]
    wa, wb = pair_descriptors(spec, spec)
    np.testing.assert_array_equal(wa, wb)
    x = orientation_operators(v, f, basis, wa[:, ::20])
    y = orientation_operators(v * [-1.0, 1.0, 1.0], f, basis, wa[:, ::20])  # = -x
    eye = np.eye(K)
    np.testing.assert_allclose(descriptor_map(spec, spec, wa, wb, K), eye, atol=1e-8)
    np.testing.assert_allclose(descriptor_map(spec, spec, wa, wb, K, (x, x)), eye, atol=1e-8)
    # Vertex i of the mirror image is vertex i: the map is the identity, which reverses
    # orientation. With the operators negated (asked to reverse) it is found again ...
    np.testing.assert_allclose(descriptor_map(spec, spec, wa, wb, K, (x, -y)), eye,
                               atol=1e-8)
    # ... while asking to preserve orientation pushes the map away from it.
    pushed = descriptor_map(spec, spec, wa, wb, K, (x, y), orientation_weight=10.0)
    assert np.abs(pushed - eye).max() > 0.1


def test_operators_of_the_wrong_size_are_refused(shape: tuple[Mesh, Spectrum]) -> None:
    _, spec = shape
    wa, wb = pair_descriptors(spec, spec)
    ops = np.zeros((2, K + 1, K + 1))
    with pytest.raises(ValueError, match="operators must be"):
        descriptor_map(spec, spec, wa, wb, K, (ops, ops))


def test_the_map_minimises_the_energy_written_out_term_by_term(
        shape: tuple[Mesh, Spectrum]) -> None:
    # The normal equations are assembled in closed form; the map must be the least-squares
    # solution of the energy in the docstring, which is checked by its gradient vanishing
    # (evaluated term by term, no Kronecker products) and by random perturbations raising it.
    _, spec = shape
    rng = np.random.default_rng(5)
    wa, wb = pair_descriptors(spec, spec)
    wb = wb + 0.1 * rng.standard_normal(wb.shape)
    x, y = rng.standard_normal((2, 3, K, K))
    mu, lam = 0.7, 0.05
    r = descriptor_map(spec, spec, wa, wb, K, (x, y), laplacian_weight=lam,
                       orientation_weight=mu)
    phi = spec.eigenvectors[:, :K]
    a, b = phi.T @ (spec.mass[:, None] * wa), phi.T @ (spec.mass[:, None] * wb)
    ev = spec.eigenvalues[:K] / spec.eigenvalues[:K].max()

    def energy(m: np.ndarray) -> float:
        lap = m * ev[None, :] - ev[:, None] * m
        ops = sum(np.sum((m @ yd - xd @ m) ** 2) for xd, yd in zip(x, y, strict=True))
        return float(np.sum((m @ b - a) ** 2) + lam * np.sum(lap**2) + mu * ops)

    grad = 2 * (r @ b - a) @ b.T
    lap = r * ev[None, :] - ev[:, None] * r
    grad += 2 * lam * (lap * ev[None, :] - ev[:, None] * lap)
    for xd, yd in zip(x, y, strict=True):
        res = r @ yd - xd @ r
        grad += 2 * mu * (res @ yd.T - xd.T @ res)
    assert np.abs(grad).max() < 1e-8 * max(1.0, np.abs(a @ b.T).max())
    base = energy(r)
    assert all(energy(r + 1e-3 * rng.standard_normal(r.shape)) > base for _ in range(5))
