"""Functional maps from descriptors, with orientation-preserving operators.

A start for :func:`rmvm.correspondence.correspond` that does not come from the sign search
of the eigenvectors: the linear map between the two spectral bases that best carries one
mesh's descriptors onto the other's (Ovsjanikov et al., "Functional maps", 2012), commutes
with the Laplacians, and commutes with the *orientation-preserving operators* of Ren et
al. ("Continuous and orientation-preserving correspondences via functional maps", 2018).
The operator of a descriptor ``f`` takes a function ``g`` to ``<n x grad f, grad g>``
(``n``: the outward unit normal), the derivative of ``g`` along the descriptor's
isolines turned by a right angle. A map that preserves orientation carries one mesh's
operator onto the other's; a reflection carries it onto its negative. So the fit tells a
body from its mirror image where the spectra cannot, and the descriptors (wave kernel
signatures, :func:`rmvm.signatures.wave_kernel_signature`) tell the front of a body from its
back, which the lowest eigenvectors barely do.

Conventions
-----------
- Bases: the first ``k`` non-trivial, mass-orthonormal eigenvectors of each spectrum
  (``Phi``, shape ``(n_vertices, k)``).
- The map ``R`` (``k x k``) of :func:`descriptor_map` is the one
  :func:`rmvm.matching.upsample_map` takes: ``Phi_source @ R`` is compared with the rows of
  ``Phi_target``, so ``R`` carries target coefficients to source coefficients (the
  pull-back of functions along the source-to-target point map).
"""

from __future__ import annotations

import numpy as np

from rmvm.geometry import face_areas, outward_normals
from rmvm.signatures import wave_kernel_signature
from rmvm.spectrum import Spectrum

__all__ = ["descriptor_map", "face_gradients", "orientation_operators", "pair_descriptors"]

#: Wave kernel energies of the descriptors (:func:`pair_descriptors`).
N_ENERGIES = 100
#: Every ``OPERATOR_STRIDE``-th descriptor gets an orientation operator.
OPERATOR_STRIDE = 5


def pair_descriptors(source: Spectrum, target: Spectrum,
                     n_energies: int = N_ENERGIES) -> tuple[np.ndarray, np.ndarray]:
    """Wave kernel signatures of two spectra on one energy grid, each column of unit norm.

    The ``n_energies`` log-energies are evenly spaced from the smaller of the two
    spectra's first eigenvalues to the larger of their last ones, with Aubry et al.'s
    bandwidth ``sigma = 7 delta`` (``delta``: the spacing) and, unlike
    :func:`rmvm.signatures.wks_energies`, no margins: the lowest bands, which the first
    eigenvectors dominate, tell a body's front from its back best. Column ``j`` of the two
    results is the same band; each is divided by its mass-weighted norm
    (``sum_x mass(x) w(x)^2 = 1``), so that every band weighs alike.

    Returns
    -------
    source_wks : numpy.ndarray, shape (n_source, n_energies)
    target_wks : numpy.ndarray, shape (n_target, n_energies)
    """
    lo = np.log(min(float(source.eigenvalues[0]), float(target.eigenvalues[0])))
    hi = np.log(max(float(source.eigenvalues[-1]), float(target.eigenvalues[-1])))
    energies = np.linspace(lo, hi, int(n_energies))
    sigma = 7.0 * (hi - lo) / max(int(n_energies) - 1, 1)
    out = []
    for spec in (source, target):
        w = wave_kernel_signature(spec, energies, sigma)
        out.append(w / np.sqrt(spec.mass @ w**2)[None, :])
    return out[0], out[1]


def face_gradients(vertices: np.ndarray, faces: np.ndarray, values: np.ndarray
                   ) -> np.ndarray:
    """Gradients of piecewise-linear functions, one 3-vector per face and function.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (n_vertices, 3)
    faces : numpy.ndarray, shape (n_faces, 3), int64
        Non-degenerate triangles; the winding does not change the result.
    values : numpy.ndarray, shape (n_vertices, m)
        ``m`` functions by their vertex values.

    Returns
    -------
    numpy.ndarray, shape (n_faces, 3, m)
        In the plane of each face.
    """
    p = [vertices[faces[:, i]] for i in range(3)]
    cross = np.cross(p[1] - p[0], p[2] - p[0])
    twice_area = np.linalg.norm(cross, axis=1)
    normal = cross / np.maximum(twice_area, 1e-300)[:, None]
    out = np.zeros((faces.shape[0], 3, values.shape[1]))
    for i in range(3):
        # the gradient of vertex i's hat function: its opposite edge turned into the face
        hat = np.cross(normal, p[(i + 2) % 3] - p[(i + 1) % 3])
        out += (hat / np.maximum(twice_area, 1e-300)[:, None])[:, :, None] \
            * values[faces[:, i]][:, None, :]
    return out


def orientation_operators(vertices: np.ndarray, faces: np.ndarray, basis: np.ndarray,
                          descriptors: np.ndarray) -> np.ndarray:
    """Ren et al.'s orientation-preserving operators of descriptors, in a basis.

    For each descriptor ``f``, ``X[d, i, j] = sum_t area_t * mean_t(phi_i) *
    <n_t x grad f, grad phi_j>_t`` over the faces ``t`` (``n_t``: outward unit normal,
    :func:`rmvm.geometry.outward_normals`; ``mean_t``: the mean of the face's three vertex
    values): the operator ``g -> <n x grad f, grad g>`` on the span of ``basis``, projected
    back onto it. Reflecting the mesh negates every operator.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (n_vertices, 3)
    faces : numpy.ndarray, shape (n_faces, 3), int64
    basis : numpy.ndarray, shape (n_vertices, k)
        Mass-orthonormal eigenvectors.
    descriptors : numpy.ndarray, shape (n_vertices, n_descriptors)

    Returns
    -------
    numpy.ndarray, shape (n_descriptors, k, k)
    """
    fn, _ = outward_normals(vertices, faces)
    grads = face_gradients(vertices, faces, np.hstack([descriptors, basis]))
    n_desc = descriptors.shape[1]
    turned = np.cross(fn[:, :, None], grads[:, :, :n_desc], axis=1)
    along = np.einsum("tcd,tcj->tdj", turned, grads[:, :, n_desc:])
    weighted = basis[faces].mean(axis=1) * face_areas(vertices, faces)[:, None]
    # sum over faces as one matrix product: (k, n_faces) @ (n_faces, n_desc * k)
    out = (weighted.T @ along.reshape(along.shape[0], -1)).reshape(basis.shape[1], n_desc, -1)
    return np.ascontiguousarray(out.transpose(1, 0, 2))


def descriptor_map(source: Spectrum, target: Spectrum, source_descriptors: np.ndarray,
                   target_descriptors: np.ndarray, k: int,
                   operators: tuple[np.ndarray, np.ndarray] | None = None, *,
                   laplacian_weight: float = 1e-2, orientation_weight: float = 1.0
                   ) -> np.ndarray:
    """The functional map that carries descriptors, Laplacians and operators across.

    Minimises, over ``R`` (``k x k``),
    ``||R B - A||^2 + laplacian_weight * ||R L_t - L_s R||^2 + orientation_weight *
    sum_d ||R Y_d - X_d R||^2``, a linear least-squares problem in the ``k^2`` entries of
    ``R``. ``A = Phi_s^T M_s D_s`` and ``B = Phi_t^T M_t D_t`` are the descriptors'
    coefficients, ``L_s, L_t`` the eigenvalues (diagonal, divided by the largest of both),
    ``X_d, Y_d`` the two meshes' orientation operators of descriptor ``d``.

    Parameters
    ----------
    source, target : Spectrum
        At least ``k`` eigenpairs each.
    source_descriptors, target_descriptors : numpy.ndarray, shape (n_vertices, n_descriptors)
        Corresponding columns (:func:`pair_descriptors`).
    k : int
        Size of the map.
    operators : (numpy.ndarray, numpy.ndarray), optional
        The source's and the target's :func:`orientation_operators`, shape
        ``(n_operators, k, k)`` each, of the same descriptors; without them the
        orientation term is dropped.
    laplacian_weight, orientation_weight : float

    Returns
    -------
    numpy.ndarray, shape (k, k)
        See the module's conventions (target coefficients to source coefficients).
    """
    phi_s, phi_t = source.eigenvectors[:, :k], target.eigenvectors[:, :k]
    a = phi_s.T @ (source.mass[:, None] * source_descriptors)
    b = phi_t.T @ (target.mass[:, None] * target_descriptors)
    eye = np.eye(k)
    # Row-major vec: vec(R Z) = (I kron Z^T) vec(R), vec(Z R) = (Z kron I) vec(R).
    normal = np.kron(eye, b @ b.T)
    rhs = (a @ b.T).ravel()
    ls, lt = source.eigenvalues[:k], target.eigenvalues[:k]
    scale = max(float(ls.max()), float(lt.max()))
    normal += laplacian_weight * np.diag((((lt[None, :] - ls[:, None]) / scale) ** 2).ravel())
    if operators is not None and orientation_weight > 0:
        xs, ys = operators
        if xs.shape[1:] != (k, k) or ys.shape[1:] != (k, k) or len(xs) != len(ys):
            raise ValueError(f"operators must be two stacks of as many {k} x {k} matrices, "
                             f"got {xs.shape} and {ys.shape}")
        # With T_d = I kron Y_d^T - X_d kron I, sum_d T_d^T T_d is, in closed form,
        # I kron sum Y Y^T + sum X^T X kron I - sum (X kron Y + X^T kron Y^T): k^4 work
        # an operator instead of the k^6 of forming T_d^T T_d.
        term = np.kron(eye, np.einsum("dij,dkj->ik", ys, ys))
        term += np.kron(np.einsum("dji,djk->ik", xs, xs), eye)
        # sum_d X_d kron Y_d, entry (i*k + a, j*k + b) = sum_d X_d[i, j] Y_d[a, b], as one
        # product of the flattened stacks.
        cross = (xs.reshape(len(xs), -1).T @ ys.reshape(len(ys), -1))
        cross = cross.reshape(k, k, k, k).transpose(0, 2, 1, 3).reshape(k * k, k * k)
        term -= cross + cross.T
        normal += orientation_weight * term
    return np.linalg.solve(normal, rhs).reshape(k, k)
