"""Correspondence between two meshes: the matching that the class models use also gives
a vertex-to-vertex map, with no landmarks and no shared triangulation.

    python examples/correspondence.py

A mesh matched with a shuffled copy of itself shows how much of the hidden permutation is
recovered; two poses of one class (different triangulations) give a full-resolution map;
``rmvm.correspond`` gives the orientation-aware map between them.
"""

from __future__ import annotations

import numpy as np

import rmvm
from rmvm.evaluation.correspondence import match_vertices
from rmvm.matching import make_matcher
from rmvm.synthetic import make_collection


def main() -> None:
    shapes = make_collection(n_classes=1, n_poses=2, n_vertices=(500, 600))
    first, second = ((s.vertices, s.faces) for s in shapes)
    settings = rmvm.SpectrumSettings(n_eigs=10)
    matcher = make_matcher("refined")

    # 1. a shuffled copy: the right answer is known
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(first[0]))  # new vertex i is old vertex perm[i]
    inverse = np.argsort(perm)
    shuffled = (first[0][perm], inverse[first[1]])
    query, target = rmvm.compute_spectrum(first, settings), rmvm.compute_spectrum(shuffled,
                                                                                  settings)
    q, t, d2 = match_vertices(matcher, query, target, dense=True)
    exact = np.mean(perm[t] == q)
    print(f"shuffled copy: {len(q)} vertices mapped, {100 * exact:.1f}% to their own "
          f"partner, d2 = {d2:.4f}")

    # 2. two poses of the same body, triangulated independently: every vertex of the
    # second mesh gets a partner on the first, e.g. to carry a function over
    other = rmvm.compute_spectrum(second, settings)
    q, t, d2 = match_vertices(matcher, other, query, dense=True, upsample=True)
    height = first[0][:, 2]  # any per-vertex function of the first mesh
    carried = np.empty(len(second[0]))
    carried[q] = height[t]
    print(f"two poses: all {len(q)} vertices of the second mesh mapped onto "
          f"{len(np.unique(t))} distinct vertices of the first, d2 = {d2:.4f}; carried "
          f"function in [{carried.min():.2f}, {carried.max():.2f}]")
    # On collections with ground-truth correspondences (.vts files, e.g. FAUST, TOSCA),
    # rmvm.evaluation.correspondence.evaluate_correspondence measures geodesic errors.

    # 3. rmvm.correspond: the map users take away, orientation-aware (a shape is not mapped
    # onto its mirror image); `rmvm correspond A B -o map.txt` on the command line
    result = rmvm.correspond(second, first, n_eigs=30)
    print(f"rmvm.correspond: {len(result.map)} vertices mapped, orientation "
          f"{result.orientation:+.2f} (+1: preserved), {result.seconds:.1f} s")


if __name__ == "__main__":
    main()
