"""Eigensolver failure injection: every failure mode falls back or is a clear SpectrumError.

The solver entry points that :mod:`rmvm.spectrum` calls (``spla.eigsh``,
``scipy.linalg.eigh``, ``spla.lobpcg``, looked up on the modules at call time) are replaced
by fakes that fail in one documented way each. The documented order of attempts is
shift-invert at a small shift, shift-invert at a larger shift, dense (at most
``DENSE_LIMIT`` vertices), LOBPCG; every result is validated before it is accepted.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse.linalg as spla
import trimesh
from helpers import bumpy_ellipsoid
from threadpoolctl import threadpool_limits

import rmvm.spectrum as rs
from rmvm._errors import SpectrumError
from rmvm.batch import compute_spectra
from rmvm.matching import align_identity
from rmvm.mesh import mesh_from_arrays
from rmvm.mesh_io import load_mesh
from rmvm.model import embedding_of
from rmvm.spectrum import apply_sign_rule, compute_spectrum, first_eigenpairs
from rmvm.synthetic import write_collection

REAL_EIGSH = spla.eigsh
REAL_EIGH = scipy.linalg.eigh
REAL_LOBPCG = spla.lobpcg
N_EIGS = 6


@pytest.fixture(autouse=True)
def _one_blas_thread():
    # The dense fallback is a LAPACK call on a 642 x 642 matrix: 0.1 s on one thread, but
    # up to 10 s with multithreaded OpenBLAS on a loaded 2-core machine.
    with threadpool_limits(limits=1, user_api="blas"):
        yield


@pytest.fixture(scope="module")
def bumpy():
    """642 vertices, simple eigenvalues: every solver gives the same spectrum."""
    return bumpy_ellipsoid(3)


@pytest.fixture(scope="module")
def ref(bumpy):
    return compute_spectrum(bumpy, n_eigs=N_EIGS)


def _singular(*args, **kwargs):
    raise RuntimeError("Factor is exactly singular")


def _no_convergence(*args, **kwargs):
    raise spla.ArpackNoConvergence("No convergence (1 iterations, 0/7 "
                                   "eigenvectors converged)", np.array([]), np.zeros((0, 0)))


def _dense_fails(*args, **kwargs):
    raise np.linalg.LinAlgError("the leading minor of order 3 of B is not positive definite")


def _patch(monkeypatch, eigsh=None, eigh=None, lobpcg=None):
    if eigsh is not None:
        monkeypatch.setattr(rs.spla, "eigsh", eigsh)
    if eigh is not None:
        monkeypatch.setattr(rs.scipy.linalg, "eigh", eigh)
    if lobpcg is not None:
        monkeypatch.setattr(rs.spla, "lobpcg", lobpcg)


def _same_spectrum(spec, ref, rtol=1e-8, atol=1e-6):
    np.testing.assert_allclose(spec.eigenvalues, ref.eigenvalues, rtol=rtol)
    np.testing.assert_allclose(spec.eigenvectors, ref.eigenvectors, atol=atol)
    gram = spec.eigenvectors.T @ (spec.mass[:, None] * spec.eigenvectors)
    np.testing.assert_allclose(gram, np.eye(spec.n_eigs), atol=1e-10)


def _result_of(transform):
    """An ``eigsh`` that solves correctly, then ``transform``s the result."""
    def fake(*args, **kwargs):
        evals, evecs = REAL_EIGSH(*args, **kwargs)
        return transform(np.array(evals), np.array(evecs))
    return fake


# -- shift-invert failures -------------------------------------------------------------------
def test_reference_uses_the_first_shift(ref):
    assert ref.info["solver"].startswith("shift-invert(sigma=")
    assert ref.info["residual"] < 1e-10


def test_shift_invert_is_capped_far_below_arpacks_default(bumpy, ref, monkeypatch):
    # ARPACK's default of 10 n restarts let a degenerate 50k-vertex operator run for hours;
    # the cap turns that into a fallback, and a healthy mesh converges well within it.
    seen = []

    def spy(*args, **kwargs):
        seen.append(kwargs.get("maxiter"))
        return REAL_EIGSH(*args, **kwargs)

    _patch(monkeypatch, eigsh=spy)
    spec = compute_spectrum(bumpy, n_eigs=N_EIGS)
    assert seen == [rs.SHIFT_INVERT_MAXITER] and rs.SHIFT_INVERT_MAXITER < bumpy.n_vertices
    _same_spectrum(spec, ref, rtol=0, atol=0)


def test_singular_factor_at_the_first_shift_uses_the_larger_shift(bumpy, ref, monkeypatch,
                                                                   caplog):
    calls = []

    def fake(*args, **kwargs):
        calls.append(kwargs["sigma"])
        if len(calls) == 1:
            raise RuntimeError("Factor is exactly singular")
        return REAL_EIGSH(*args, **kwargs)

    _patch(monkeypatch, eigsh=fake)
    with caplog.at_level(logging.WARNING, logger="rmvm.spectrum"):
        spec = compute_spectrum(bumpy, n_eigs=N_EIGS)
    assert len(calls) == 2 and abs(calls[1]) > 100 * abs(calls[0])
    assert spec.info["solver"] == f"shift-invert(sigma={calls[1]:.3g})"
    assert spec.info["solver"] != ref.info["solver"]
    assert "Factor is exactly singular" in caplog.text and "bumpy" in caplog.text
    _same_spectrum(spec, ref)


def test_singular_factor_everywhere_falls_back_to_dense(bumpy, ref, monkeypatch):
    _patch(monkeypatch, eigsh=_singular)
    spec = compute_spectrum(bumpy, n_eigs=N_EIGS)
    assert spec.info["solver"] == "dense"
    _same_spectrum(spec, ref)


def test_arpack_no_convergence_falls_back_to_dense(bumpy, ref, monkeypatch, caplog):
    _patch(monkeypatch, eigsh=_no_convergence)
    with caplog.at_level(logging.WARNING, logger="rmvm.spectrum"):
        spec = compute_spectrum(bumpy, n_eigs=N_EIGS)
    assert spec.info["solver"] == "dense"
    assert "No convergence" in caplog.text
    _same_spectrum(spec, ref)


def test_dense_failure_falls_back_to_lobpcg(bumpy, ref, monkeypatch):
    _patch(monkeypatch, eigsh=_singular, eigh=_dense_fails)
    spec = compute_spectrum(bumpy, n_eigs=N_EIGS)
    assert spec.info["solver"] == "lobpcg"
    _same_spectrum(spec, ref, rtol=1e-7, atol=1e-4)


def test_above_the_dense_limit_lobpcg_follows_shift_invert(bumpy, ref, monkeypatch):
    dense_calls = []

    def eigh(*args, **kwargs):
        dense_calls.append(1)
        return REAL_EIGH(*args, **kwargs)

    monkeypatch.setattr(rs, "DENSE_LIMIT", bumpy.n_vertices - 1)
    _patch(monkeypatch, eigsh=_singular, eigh=eigh)
    spec = compute_spectrum(bumpy, n_eigs=N_EIGS)
    assert spec.info["solver"] == "lobpcg" and not dense_calls
    _same_spectrum(spec, ref, rtol=1e-7, atol=1e-4)


# -- results that must be rejected -----------------------------------------------------------
def _nan_value(evals, evecs):
    evals[2] = np.nan
    return evals, evecs


def _nan_vector(evals, evecs):
    evecs[5, 3] = np.nan
    return evals, evecs


def _negative(evals, evecs):
    evals[1:3] = -evals[1:3]
    return evals, evecs


def _slightly_negative_lambda0(evals, evecs):
    # Small enough to pass the residual test: a PSD problem still cannot have it.
    evals[0] = -1e-3 * evals[1]
    return evals, evecs


def _one_too_few(evals, evecs):
    return evals[:-1], evecs[:, :-1]


def _one_too_many(evals, evecs):
    return np.append(evals, evals[-1]), np.column_stack([evecs, evecs[:, -1]])


def _wrong_rows(evals, evecs):
    return evals, evecs[:-1]


def _duplicate_vector(evals, evecs):
    # An ARPACK "ghost": one eigenpair twice, the next one lost; residuals are all small.
    evals[3], evecs[:, 3] = evals[2], evecs[:, 2]
    return evals, evecs


def _zero_vector(evals, evecs):
    evecs[:, 4] = 0.0  # residual 0, so only the orthogonality check can see it
    return evals, evecs


def _skip_first(*args, **kwargs):
    # Eigenpairs 1..k instead of 0..k-1: valid pairs, but the spectrum would shift by one.
    kwargs["k"] += 1
    evals, evecs = REAL_EIGSH(*args, **kwargs)
    order = np.argsort(evals)
    return evals[order][1:], evecs[:, order][:, 1:]


BAD_RESULTS = {
    "nan-eigenvalue": (_result_of(_nan_value), "non-finite"),
    "nan-eigenvector": (_result_of(_nan_vector), "non-finite"),
    "negative-eigenvalues": (_result_of(_negative), "negative eigenvalue"),
    "slightly-negative-lambda0": (_result_of(_slightly_negative_lambda0), "negative eigenvalue"),
    "one-too-few": (_result_of(_one_too_few), "6 eigenpairs, expected 7"),
    "one-too-many": (_result_of(_one_too_many), "8 eigenpairs, expected 7"),
    "wrong-rows": (_result_of(_wrong_rows), "eigenvectors of shape (641, 7), expected (642, 7)"),
    "duplicate-eigenvector": (_result_of(_duplicate_vector), "not mass-orthogonal"),
    "missed-null-vector": (_skip_first, "smallest eigenvalue"),
    "zero-eigenvector": (_result_of(_zero_vector), "zero eigenvector"),
}


@pytest.mark.parametrize("case", sorted(BAD_RESULTS))
def test_bad_shift_invert_result_falls_back_to_dense(case, bumpy, ref, monkeypatch, caplog):
    fake, reason = BAD_RESULTS[case]
    _patch(monkeypatch, eigsh=fake)
    with caplog.at_level(logging.WARNING, logger="rmvm.spectrum"):
        spec = compute_spectrum(bumpy, n_eigs=N_EIGS)
    assert spec.info["solver"] == "dense"
    assert reason in caplog.text
    _same_spectrum(spec, ref)


@pytest.mark.parametrize("case", sorted(BAD_RESULTS))
def test_bad_result_from_every_solver_is_a_spectrum_error(case, bumpy, monkeypatch):
    fake, reason = BAD_RESULTS[case]
    _patch(monkeypatch, eigsh=fake, eigh=_dense_fails, lobpcg=_singular)
    with pytest.raises(SpectrumError) as info:
        compute_spectrum(bumpy, n_eigs=N_EIGS)
    msg = str(info.value)
    assert msg.startswith("bumpy: no eigensolver succeeded")
    assert reason in msg
    assert "dense: the leading minor" in msg and "lobpcg: Factor is exactly singular" in msg


def test_every_solver_failing_names_each_attempt(bumpy, monkeypatch):
    _patch(monkeypatch, eigsh=_no_convergence, eigh=_dense_fails,
           lobpcg=lambda *a, **k: (np.full(7, np.nan), np.full((bumpy.n_vertices, 7), np.nan)))
    with pytest.raises(SpectrumError) as info:
        compute_spectrum(bumpy, n_eigs=N_EIGS)
    parts = str(info.value).split("; ")
    assert len(parts) == 4
    assert parts[0].startswith("bumpy: no eigensolver succeeded (shift-invert(sigma=")
    assert "No convergence" in parts[0] and "No convergence" in parts[1]
    assert parts[2].startswith("dense: ") and parts[3].startswith("lobpcg: non-finite")


# -- in a batch ------------------------------------------------------------------------------
def test_a_failing_mesh_in_a_batch_is_reported_and_the_others_finish(tmp_path, monkeypatch):
    manifest = write_collection(tmp_path / "coll", n_classes=1, n_poses=3, seed=3,
                                n_vertices=(300, 400))
    paths = sorted(manifest.parent.glob("*/*.off"))
    sizes = [load_mesh(p).n_vertices for p in paths]
    assert len(set(sizes)) == 3
    target = sizes[1]

    def failing_for_target(real):
        def fake(a, *args, **kwargs):
            if a.shape[0] == target:
                raise RuntimeError("Factor is exactly singular")
            return real(a, *args, **kwargs)
        return fake

    _patch(monkeypatch, eigsh=failing_for_target(REAL_EIGSH),
           eigh=failing_for_target(REAL_EIGH), lobpcg=failing_for_target(REAL_LOBPCG))
    res = compute_spectra(paths, n_eigs=N_EIGS)
    assert res.ok == [0, 2] and list(res.failures) == [1]
    msg = res.failures[1]
    assert msg.startswith(f"{paths[1]}: no eigensolver succeeded")
    assert msg.count("Factor is exactly singular") == 4
    assert all(res.spectra[i].info["solver"].startswith("shift-invert") for i in (0, 2))


# -- repeated eigenvalues --------------------------------------------------------------------
@pytest.fixture(scope="module")
def sphere():
    s = trimesh.creation.icosphere(subdivisions=3)
    return mesh_from_arrays(s.vertices, s.faces, source="sphere")


def test_sphere_degenerate_blocks_are_mass_orthonormal_and_span_the_eigenspaces(sphere,
                                                                                  monkeypatch):
    # l = 1 (multiplicity 3) and l = 2 (multiplicity 5): 8 eigenpairs end on a block edge.
    spec = compute_spectrum(sphere, n_eigs=8)
    lam = spec.eigenvalues
    assert np.ptp(lam[:3]) < 1e-8 * lam[0] and np.ptp(lam[3:]) < 1e-8 * lam[3]
    assert lam[3] / lam[0] == pytest.approx(3.0, rel=0.02)  # 6/2 on the unit sphere
    gram = spec.eigenvectors.T @ (spec.mass[:, None] * spec.eigenvectors)
    np.testing.assert_allclose(gram, np.eye(8), atol=1e-10)

    _patch(monkeypatch, eigsh=_singular)
    dense = compute_spectrum(sphere, n_eigs=8)
    assert dense.info["solver"] == "dense"
    np.testing.assert_allclose(dense.eigenvalues, lam, rtol=1e-9)
    # Inside a block the basis is the solver's choice; the eigenspace is not.
    for block in (slice(0, 3), slice(3, 8)):
        a, b = spec.stiefel()[:, block], dense.stiefel()[:, block]
        np.testing.assert_allclose(a @ a.T, b @ b.T, atol=1e-8)
    # ... and the model's distance, which optimises over rotations, does not see the basis.
    assert align_identity(embedding_of(spec), embedding_of(dense)).d2 < 1e-8


def test_sign_rule_and_truncation_on_degenerate_blocks(sphere):
    spec = compute_spectrum(sphere, n_eigs=8)
    phi, mass = spec.eigenvectors, spec.mass
    np.testing.assert_array_equal(apply_sign_rule(phi, mass), phi)  # signs already fixed
    third = mass @ phi**3
    weak = np.abs(third) <= 1e-6 * (mass @ np.abs(phi) ** 3)
    extreme = phi[np.argmax(np.abs(phi), axis=0), np.arange(8)]
    assert np.all(np.where(weak, extreme, third) > 0)
    # A sign flip of any column is undone by the rule.
    flipped = phi * np.array([-1, 1, -1, 1, 1, -1, 1, -1])
    np.testing.assert_array_equal(apply_sign_rule(flipped, mass), phi)
    # Cutting on a block edge keeps the columns; cutting inside a block keeps an arbitrary
    # (solver-chosen) orthonormal part of the eigenspace, still mass-orthonormal.
    three = first_eigenpairs(spec, 3, "test")
    np.testing.assert_array_equal(three.eigenvectors, phi[:, :3])
    two = first_eigenpairs(spec, 2, "test")
    assert two.n_eigs == 2 and two.settings["n_eigs"] == 2
    np.testing.assert_allclose(two.eigenvectors.T @ (mass[:, None] * two.eigenvectors),
                               np.eye(2), atol=1e-10)
    assert first_eigenpairs(spec, 8, "test") is spec
    with pytest.raises(ValueError, match=r"test \(sphere\) has 8 eigenpairs, needs n_eigs=9"):
        first_eigenpairs(spec, 9, "test")


def test_disconnected_mesh_with_a_positive_rounding_level_eigenvalue_is_refused():
    # Two spheres kept together: lambda_1 is a second null vector, 1e-13 *above* zero here,
    # which the solvers return correctly; the spectrum must still be refused.
    s = trimesh.creation.icosphere(subdivisions=3)
    v = np.vstack([s.vertices, s.vertices + 5.0])
    f = np.vstack([s.faces, s.faces + len(s.vertices)])
    two = mesh_from_arrays(v, f, components="all", source="two.off")
    with pytest.raises(SpectrumError, match=r"two.off: zero \(to rounding\).*disconnected"):
        compute_spectrum(two, n_eigs=5)
