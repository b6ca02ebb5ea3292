"""Compare methods on the same folds and cached spectra: RMVM against the ShapeDNA, HKS
and WKS baselines (what ``rmvm evaluate DATASET --methods rmvm,shapedna,hks,wks`` runs).

    python examples/compare_methods.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import rmvm
from rmvm.evaluation import run_evaluation
from rmvm.synthetic import write_collection


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        manifest = write_collection(Path(tmp) / "meshes", n_classes=3, n_poses=4,
                                    n_vertices=(300, 400))
        run = run_evaluation(
            manifest,
            methods=["rmvm", "shapedna", "hks", "wks"],
            params={"n_eigs": 8, "matching": "sampled", "n_samples": 80,
                    "eigen_model": "pooled"},
            settings=rmvm.SpectrumSettings(n_eigs=8),
            folds=2,
            cache=rmvm.SpectrumCache(Path(tmp) / "cache"),
        )
        print(f"{run.name}: {run.n_meshes} meshes, {run.wall_seconds:.1f} s")
        print(f"{'method':10} {'mAP':>6} {'accuracy':>9} {'NN':>6}")
        for row in run.rows():
            nn = row["retrieval"].get("nn")
            print(f"{row['method']:10} {row['map']:6.1f} {row['accuracy']:8.1f}% "
                  f"{'' if nn is None else f'{nn:6.1f}'}")  # percentages


if __name__ == "__main__":
    main()
