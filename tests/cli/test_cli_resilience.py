"""Interrupted and concurrent ``rmvm spectrum`` runs on one cache; cache-key versions.

The command runs as a real subprocess (``sys.executable -c "... rmvm.cli.main()"``, what
the ``rmvm`` console script does) with one BLAS thread, so that every run computes the
same bits. Nothing here is timed: processes are interrupted once the cache folder shows a
first finished entry, and each test asserts that the interruption came mid-way.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import rmvm.cache
from rmvm.batch import compute_spectra
from rmvm.cache import SPECTRUM_VERSION, SpectrumCache, spectrum_key
from rmvm.laplacian import IMPLEMENTATION_VERSION, implementation_version
from rmvm.mesh_io import load_mesh
from rmvm.spectrum import SpectrumSettings
from rmvm.synthetic import write_collection

N_EIGS = 12
_MAIN = "import sys; from rmvm.cli import main; sys.exit(main())"
#: Safety net against a hung child only (never an assertion on speed).
_HANG = 120.0


def _env(tmp_path: Path) -> dict[str, str]:
    return dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                MKL_NUM_THREADS="1", RMVM_CACHE_DIR=str(tmp_path / "default-cache"))


def _cmd(paths, cache: Path, *extra: str) -> list[str]:
    return [sys.executable, "-c", _MAIN, "spectrum", *map(str, paths), "--cache", str(cache),
            "-p", str(N_EIGS), "--json", "--no-progress", *extra]


def _lower_priority() -> None:
    # The child runs at a lower priority than this test, so that on a loaded machine the
    # test still gets to send its signal before the child has finished every mesh (seen:
    # under a load of ~6 on 2 cores the child finished all 12 first).
    os.nice(10)
    # A shell starts background jobs (``pytest &``) with SIGINT ignored, which a child
    # inherits: restore the default, or the Ctrl-C test's signal is never seen.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(paths, cache: Path, env, *extra: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(_cmd(paths, cache, *extra), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, preexec_fn=_lower_priority,
                            **kwargs)


def _entries(cache: Path) -> list[Path]:
    return sorted(cache.rglob("*.npz"))


def _interrupt_after_first_entry(proc: subprocess.Popen, cache: Path, send) -> bool:
    """Call ``send()`` as soon as ``cache`` holds a finished entry; ``False`` when the child
    exited before that could happen (on a loaded machine this process may be starved)."""
    deadline = time.monotonic() + _HANG
    while proc.poll() is None and not _entries(cache):
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("child made no cache entry (hung?)")
        time.sleep(0.002)
    if proc.poll() is None:
        send()
        return True
    return False


def _communicate(proc: subprocess.Popen) -> tuple[str, str]:
    try:
        out, err = proc.communicate(timeout=_HANG)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("child did not exit")
    return out.decode(), err.decode()


def _bits(spec) -> tuple:
    return tuple((a.dtype.str, a.shape, a.tobytes())
                 for a in (spec.eigenvalues, spec.eigenvectors, spec.mass, spec.order))


@pytest.fixture(scope="module")
def collection(tmp_path_factory):
    """12 synthetic meshes (1500-2000 vertices, a few tenths of a second each) and keys."""
    root = tmp_path_factory.mktemp("resilience")
    manifest = write_collection(root / "meshes", n_classes=3, n_poses=4, seed=7,
                                n_vertices=(1500, 2000))
    paths = sorted(manifest.parent.glob("*/*.off"))
    settings = SpectrumSettings("cotangent", N_EIGS)
    keys = [spectrum_key(load_mesh(p), settings) for p in paths]
    assert len(paths) == 12 and len(set(keys)) == 12
    return root, paths, keys


@pytest.fixture(scope="module")
def reference(collection):
    """One uninterrupted run into its own cache: key -> spectrum bits, and its JSON."""
    root, paths, keys = collection
    cache = root / "reference-cache"
    proc = _start(paths, cache, _env(root), "--jobs", "1")
    out, err = _communicate(proc)
    assert proc.returncode == 0, err
    res = json.loads(out)
    assert res["n_cached"] == 0 and len(res["spectra"]) == 12 and not res["failures"]
    store = SpectrumCache(cache)
    return {k: _bits(store.get(k)) for k in keys}, res


def _assert_cache_equals_reference(cache: Path, keys, reference, expected=None) -> None:
    """Every ``*.npz`` is a readable entry of a known key, bit for bit the reference."""
    ref_bits, _ = reference
    store = SpectrumCache(cache)
    found = {p.stem for p in _entries(cache)}
    assert found <= set(keys)
    if expected is not None:
        assert found == set(expected)
    for key in found:
        spec = store.get(key)
        assert spec is not None, f"entry {key} does not read back"
        assert _bits(spec) == ref_bits[key]


# -- (a) SIGKILL mid-run, then resume ----------------------------------------------------------
def test_sigkill_mid_run_leaves_complete_entries_and_the_rerun_reuses_them(collection,
                                                                          reference):
    root, paths, keys = collection
    env = _env(root)
    for attempt in range(3):  # as in the Ctrl-C test: a run that finished first tests nothing
        cache = root / f"killed-cache-{attempt}"
        proc = _start(paths, cache, env, "--jobs", "1")
        sent = _interrupt_after_first_entry(proc, cache, proc.kill)
        _communicate(proc)
        if sent:
            break
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    before = _entries(cache)
    assert 1 <= len(before) < len(paths), "the kill did not come mid-way"
    # What a kill during a write can leave behind: a temporary file beside the entries.
    # It is not an entry (not ``*.npz``) and must not disturb anything.
    stray = before[0].parent / f".{before[0].name}.abc123.tmp"
    stray.write_bytes(b"PK\x03\x04 half a zip")
    _assert_cache_equals_reference(cache, keys, reference)
    mtimes = {p: p.stat().st_mtime_ns for p in before}

    proc = _start(paths, cache, env, "--jobs", "1")
    out, err = _communicate(proc)
    assert proc.returncode == 0, err
    res = json.loads(out)
    assert res["n_cached"] == len(before)  # exactly the entries finished before the kill
    assert {p: p.stat().st_mtime_ns for p in before} == mtimes  # reused, not rewritten
    _assert_cache_equals_reference(cache, keys, reference, expected=keys)
    assert res["spectra"] == reference[1]["spectra"]  # same paths, eigenvalues, solvers


# -- (b) two writers on one cache --------------------------------------------------------------
def test_two_concurrent_runs_on_one_cache_agree_with_a_serial_run(collection, reference):
    root, paths, keys = collection
    cache = root / "shared-cache"
    env = _env(root)
    # Overlapping halves, the second in reverse order, so both reach meshes 4-7 together.
    first, second = paths[:8], paths[4:][::-1]
    procs = [_start(first, cache, env, "--jobs", "1"), _start(second, cache, env, "--jobs", "1")]
    results = []
    for proc in procs:
        out, err = _communicate(proc)
        assert proc.returncode == 0, err
        results.append(json.loads(out))
    for res, subset in zip(results, (first, second), strict=True):
        assert [r["path"] for r in res["spectra"]] == [str(p) for p in subset]
        assert not res["failures"]
        ref_rows = {r["path"]: r for r in reference[1]["spectra"]}
        assert all(r == ref_rows[r["path"]] for r in res["spectra"])
    _assert_cache_equals_reference(cache, keys, reference, expected=keys)
    assert not list(cache.rglob("*.tmp"))  # every temporary file was renamed or removed


_WRITER = """
import sys
from rmvm.cache import SpectrumCache
src, dst, key, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
spec = SpectrumCache(src).get(key)
out = SpectrumCache(dst)
for _ in range(n):
    out.put("0" * 64, spec)
"""


def test_racing_puts_of_one_key_never_expose_a_partial_entry(collection, reference):
    # Two processes rewrite the same entry 40 times each while this one reads it.
    root, paths, keys = collection
    cache = root / "race-cache"
    src = root / "reference-cache"
    env = _env(root)
    writers = [subprocess.Popen([sys.executable, "-c", _WRITER, str(src), str(cache), key,
                                 "40"],
                                stderr=subprocess.PIPE, env=env) for key in keys[:2]]
    store = SpectrumCache(cache)
    allowed = {reference[0][keys[0]], reference[0][keys[1]]}
    reads = 0
    deadline = time.monotonic() + _HANG
    while any(w.poll() is None for w in writers) and time.monotonic() < deadline:
        if store.path("0" * 64).is_file():
            spec = store.get("0" * 64)
            assert spec is not None, "a reader saw a partial entry"
            assert _bits(spec) in allowed
            reads += 1
        time.sleep(0.001)
    for w in writers:
        _, err = w.communicate(timeout=_HANG)
        assert w.returncode == 0, err.decode()
    assert reads > 0
    assert _bits(store.get("0" * 64)) in allowed
    assert sorted(p.name for p in cache.rglob("*")) == ["00", "0" * 64 + ".npz"]


# -- (c) Ctrl-C --------------------------------------------------------------------------------
@pytest.mark.parametrize("jobs", ["1", "2"])
def test_ctrl_c_exits_130_with_one_line_and_keeps_finished_entries(collection, reference,
                                                                   jobs):
    root, paths, keys = collection
    # A terminal's Ctrl-C signals the whole process group (workers too, with --jobs 2). A
    # run that finished before the signal could be sent tests nothing: run it again (with
    # a fresh cache), at most three times.
    for attempt in range(3):
        cache = root / f"interrupted-cache-{jobs}-{attempt}"
        proc = _start(paths, cache, _env(root), "--jobs", jobs, start_new_session=True)
        sent = _interrupt_after_first_entry(
            proc, cache, lambda proc=proc: os.killpg(proc.pid, signal.SIGINT))
        out, err = _communicate(proc)
        if sent:
            break
    assert proc.returncode == 130, f"exit {proc.returncode} (finished before Ctrl-C?): {err}"
    assert "Traceback" not in err
    assert err.splitlines() == ["rmvm: interrupted"]
    assert out == ""
    finished = _entries(cache)
    assert 1 <= len(finished) < len(paths)
    _assert_cache_equals_reference(cache, keys, reference)
    assert not list(cache.rglob("*.tmp"))  # an interrupted write removes its temporary file


# -- cache keys carry implementation versions --------------------------------------------------
def test_operator_and_spectrum_versions_are_part_of_the_key(collection, monkeypatch):
    _, paths, _ = collection
    mesh = load_mesh(paths[0])
    cot, belkin = SpectrumSettings("cotangent", N_EIGS), SpectrumSettings("belkin", N_EIGS)
    k_cot, k_belkin = spectrum_key(mesh, cot), spectrum_key(mesh, belkin)
    assert implementation_version("belkin-geodesic") == IMPLEMENTATION_VERSION["belkin-geodesic"]
    with pytest.raises(ValueError, match="unknown Laplacian operator 'nope'"):
        implementation_version("nope")

    monkeypatch.setitem(IMPLEMENTATION_VERSION, "cotangent",
                        IMPLEMENTATION_VERSION["cotangent"] + 1)
    assert spectrum_key(mesh, cot) != k_cot
    assert spectrum_key(mesh, belkin) == k_belkin  # other operators keep their entries
    monkeypatch.undo()
    assert spectrum_key(mesh, cot) == k_cot

    monkeypatch.setattr(rmvm.cache, "SPECTRUM_VERSION", SPECTRUM_VERSION + 1)
    assert spectrum_key(mesh, cot) != k_cot
    assert spectrum_key(mesh, belkin) != k_belkin


def test_a_version_bump_is_a_cache_miss_not_a_stale_hit(collection, tmp_path, monkeypatch):
    _, paths, _ = collection
    cache = SpectrumCache(tmp_path / "cache")
    assert compute_spectra(paths[:1], n_eigs=6, cache=cache).n_cached == 0
    assert compute_spectra(paths[:1], n_eigs=6, cache=cache).n_cached == 1
    monkeypatch.setitem(IMPLEMENTATION_VERSION, "cotangent",
                        IMPLEMENTATION_VERSION["cotangent"] + 1)
    assert compute_spectra(paths[:1], n_eigs=6, cache=cache).n_cached == 0
    assert compute_spectra(paths[:1], n_eigs=6, cache=cache).n_cached == 1
    monkeypatch.setattr(rmvm.cache, "SPECTRUM_VERSION", SPECTRUM_VERSION + 1)
    again = compute_spectra(paths[:1], n_eigs=6, cache=cache)
    assert again.n_cached == 0 and again.ok == [0]
    assert len(_entries(tmp_path / "cache")) == 3
    np.testing.assert_array_equal(
        again.spectra[0].eigenvalues,
        compute_spectra(paths[:1], n_eigs=6, cache=cache).spectra[0].eigenvalues)
