"""Every script of ``examples/`` runs to the end on the embedded synthetic data and prints
its known answers (so that none goes stale)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

#: script -> lines its output must contain (known answers on the synthetic collection)
EXPECTED = {
    "classify_your_meshes.py": ["accuracy on held-out meshes: 1.00",
                                "a trimesh.Trimesh is classified as class-0",
                                "a (vertices, faces) pair is classified as class-0"],
    "retrieval.py": ["ranking for class class-0:", "model-as-query over 2 folds: mAP 100.0"],
    "compare_methods.py": ["rmvm        100.0    100.0%", "shapedna", "hks", "wks"],
    "correspondence.py": ["100.0% to their own partner, d2 = 0.0000",
                          "all 576 vertices of the second mesh mapped"],
    "dask_cluster.py": ["6 spectra on 2 Dask workers", "same posteriors as a serial run: True"],
    "explain.py": ["lower against its own class: True", "held-out mesh: predicted class-0",
                   "wrote explain.ply: "],
}


def test_every_example_is_tested():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(EXPECTED)


@pytest.mark.parametrize("script", sorted(EXPECTED))
def test_example_runs(script, tmp_path):
    if script == "dask_cluster.py":
        pytest.importorskip("distributed")
    env = {**os.environ, "RMVM_CACHE_DIR": str(tmp_path / "cache"), "PYTHONHASHSEED": "0"}
    proc = subprocess.run([sys.executable, str(EXAMPLES / script)], capture_output=True,
                          text=True, timeout=300, cwd=tmp_path, env=env, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for line in EXPECTED[script]:
        assert line in proc.stdout, f"{line!r} not in the output:\n{proc.stdout}"
