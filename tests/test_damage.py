"""Damage profiles: known displacements, determinism, the cache, the settings."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import bumpy_ellipsoid

from rmvm.cache import SpectrumCache
from rmvm.damage import DamageSettings, _draws, damage_profile, damage_profiles, working_mesh
from rmvm.mesh import mesh_from_arrays
from rmvm.mesh_io import load_mesh
from rmvm.spectrum import SpectrumSettings, compute_spectrum
from rmvm.transforms import apply_transform

SETTINGS = SpectrumSettings(n_eigs=8)


@pytest.fixture(scope="module")
def mesh():
    return bumpy_ellipsoid(subdivisions=3)  # 642 vertices


def test_identity_damage_moves_nothing(mesh):
    profile = damage_profile(mesh, SETTINGS, DamageSettings(n_copies=3, kinds=("isometry",)))
    assert profile.shape == (3, 8)
    np.testing.assert_array_equal(profile, 0.0)


def test_scaling_moves_nothing_on_normalised_spectra(mesh):
    # spectra of unit-area meshes are scale-invariant: at full resolution the displacement
    # is zero to rounding; at a working resolution the decimation of the scaled mesh is
    # not exactly the scaled decimation, which moves the spectrum by under 2 %
    exact = damage_profile(mesh, SETTINGS, DamageSettings(n_copies=4, kinds=("scale",),
                                                          n_vertices=0))
    np.testing.assert_allclose(exact, 0.0, atol=1e-8)
    coarse = damage_profile(mesh, SETTINGS, DamageSettings(n_copies=4, kinds=("scale",),
                                                           n_vertices=300))
    assert np.abs(coarse).max() < 0.02


def test_cuts_move_the_eigenvalues_and_filling_the_cut_moves_them_less(mesh):
    # cutting 5-40 % of a closed surface off leaves a smaller, open one: at unit area and
    # with its rim open, the eigenvalues move by far more than a pose spread (several per
    # cent); closing the rim (the default) takes the boundary's share of that away
    damage = DamageSettings(n_copies=4, kinds=("partiality",))
    opened = damage_profile(mesh, SETTINGS.replace(fill_holes=False), damage)
    assert np.isfinite(opened).all()
    assert np.abs(opened).max(axis=1).min() > 0.1
    filled = damage_profile(mesh, SETTINGS, damage)
    assert np.isfinite(filled).all()
    assert (np.abs(filled).mean(axis=1) < 0.5 * np.abs(opened).mean(axis=1)).all()


def test_profiles_are_deterministic_and_seeded(mesh):
    a = damage_profile(mesh, SETTINGS, DamageSettings(n_copies=3))
    b = damage_profile(mesh, SETTINGS, DamageSettings(n_copies=3))
    c = damage_profile(mesh, SETTINGS, DamageSettings(n_copies=3, seed=1))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_default_profile_is_at_the_resolution_of_the_spectra(mesh):
    # by default a copy is damaged and solved as the mesh's own spectrum is: its row is
    # the difference of the two spectra at the mesh's resolution, computed here by hand
    assert DamageSettings().n_vertices == 0
    damage = DamageSettings(n_copies=3, kinds=("noise",))
    profile = damage_profile(mesh, SETTINGS, damage)
    ref = np.log(compute_spectrum(mesh, SETTINGS).eigenvalues)
    for c, spec in enumerate(_draws(mesh, damage)):
        copy = apply_transform(mesh, spec, seed=damage.seed + 1 + c)
        expected = np.log(compute_spectrum(copy, SETTINGS).eigenvalues) - ref
        np.testing.assert_allclose(profile[c], expected, rtol=0, atol=1e-12)
    # decimating the noisy copy smooths much of the noise away: a working resolution
    # shows a smaller displacement than the one a noisy mesh scored at full resolution has
    coarse = damage_profile(mesh, SETTINGS, dataclasses.replace(damage, n_vertices=200))
    assert np.abs(coarse).mean() < 0.8 * np.abs(profile).mean()  # 0.028 against 0.043


def test_working_mesh_decimates_to_about_the_target(mesh):
    small = working_mesh(mesh, 200)
    assert 180 <= len(small.vertices) <= 220
    assert working_mesh(mesh, 0) is mesh and working_mesh(mesh, 10_000) is mesh
    # the coarse spectrum is close to the fine one: the bias the displacement cancels
    fine, coarse = (compute_spectrum(m, SETTINGS).eigenvalues for m in (mesh, small))
    assert np.abs(np.log(coarse / fine)).max() < 0.1


def test_batch_uses_the_cache(tmp_path, mesh):
    path = tmp_path / "m.off"
    v, f = mesh.vertices, mesh.faces
    path.write_text("OFF\n" + f"{len(v)} {len(f)} 0\n"
                    + "".join(f"{x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in v)
                    + "".join(f"3 {a} {b} {c}\n" for a, b, c in f))
    bad = tmp_path / "bad.off"
    bad.write_text("not a mesh")
    cache = SpectrumCache(tmp_path / "cache")
    how = DamageSettings(n_copies=2)
    first = damage_profiles([path, bad], SETTINGS, how, cache=cache)
    assert first[1] is None  # one bad file never loses the others
    assert len(list((tmp_path / "cache").rglob("damage-*.npz"))) == 1
    again = damage_profiles([path], SETTINGS, how, cache=cache)
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[0], damage_profile(load_mesh(path), SETTINGS, how))


@pytest.mark.parametrize("kwargs", [{"n_copies": 0}, {"n_vertices": 50}, {"seed": -1},
                                    {"kinds": ()}, {"kinds": ("melt",)}])
def test_settings_are_validated(kwargs):
    with pytest.raises(ValueError):
        DamageSettings(**kwargs)


def test_small_meshes_are_kept_whole():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    tet = mesh_from_arrays(v, f)
    assert working_mesh(tet, 100) is tet
