"""Explaining a score: where a mesh departs from its class.

    python examples/explain.py

Fits two synthetic classes, then asks of one mesh of each which parts of it the first
class's centroid does not explain (the per-vertex residual of its aligned eigenvectors)
and which eigenvalues weigh most in its eigenvalue term; writes a coloured PLY. On the
command line: ``rmvm explain MESH MODEL -o DIR`` (also a PNG, with matplotlib).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

import rmvm
from rmvm.explanation import write_ply
from rmvm.synthetic import make_collection


def main() -> None:
    shapes = make_collection(n_classes=2, n_poses=4, n_vertices=(400, 450))
    meshes = [rmvm.mesh_from_arrays(s.vertices, s.faces) for s in shapes]
    labels = [s.label for s in shapes]
    train = [i for i, s in enumerate(shapes) if s.pose < 3]
    clf = rmvm.RMVMClassifier(n_eigs=10, eigen_model="pooled", matching="sampled",
                              n_samples=100)
    clf.fit([meshes[i] for i in train], [labels[i] for i in train])

    own = rmvm.explain(meshes[0], clf, "class-0")  # a training mesh of class-0
    other = rmvm.explain(meshes[4], clf, "class-0")  # a training mesh of class-1
    print(f"class-0 mesh against class-0: median residual {np.median(own.residual):.2f}, "
          f"d2 {own.d2:.3f}")
    print(f"class-1 mesh against class-0: median residual {np.median(other.residual):.2f}, "
          f"d2 {other.d2:.3f}")
    print("lower against its own class:",
          bool(np.median(own.residual) < np.median(other.residual)))

    held_out = rmvm.explain(meshes[3], clf)  # pose 3 was not trained on: predicted class
    print(f"held-out mesh: predicted {held_out.predicted} (posterior "
          f"{held_out.probability:.3f}); score = {held_out.eigenvalue_term:.2f} + "
          f"{held_out.vector_weight:g} x {held_out.eigenvector_term:.2f}")
    terms = held_out.eigen
    for k in terms.top(3):
        print(f"  lambda_{k + 1}: {terms.eigenvalues[k]:.1f} against {terms.expected[k]:.1f} "
              f"expected (z {terms.z[k]:+.2f}), contribution {terms.contribution[k]:.2f}")
    with tempfile.TemporaryDirectory() as folder:
        path = write_ply(held_out, Path(folder) / "explain.ply")
        print(f"wrote {path.name}: {held_out.residual.size} vertices coloured by residual")


if __name__ == "__main__":
    main()
