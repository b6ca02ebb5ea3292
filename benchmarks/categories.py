"""The category benchmark: classes of *different objects*, built from ../shared/data by path.

Every collection of ``../shared/data`` has one object (or one body) per class, in several
poses. This script writes a ``labels.csv`` manifest whose classes are categories instead:

============  ===============================================================  ==========
category      objects (source collection)                                      meshes
============  ===============================================================  ==========
``people``    the 10 FAUST subjects (faust_5k); david, michael, victoria        2 per FAUST
              (tosca_5k)                                                       subject,
                                                                               else K
``felines``   cat (tosca_5k); cat, lion (Sumner)                               K each
``horses``    horse (tosca_5k); horse (Sumner)                                 K each
``canines``   dog, wolf (tosca_5k)                                             K each
``centaur``   centaur (tosca_5k)                                               K
``gorilla``   gorilla (tosca_hires, the only collection that has it)           K
============  ===============================================================  ==========

``K`` (``--per-object``, default 6) caps the poses of each object, so that no single object
dominates its category; the poses kept are the first ``K`` of the source manifest. The
manifest holds absolute paths into the data folder; nothing is copied (the collections'
licences forbid it). Meshes are of different resolutions (about 4.3k to 25k vertices), as a
user's category collection would be.

    python benchmarks/categories.py [--data ../shared/data] [-o categories/labels.csv]

prints the class sizes; ``rmvm evaluate categories/labels.csv`` then runs on it, and
``python benchmarks/accuracy.py --sections categories`` writes ``results/categories.md``.

**Spread** (``--spread``): the held-out category collection that ranked the default below
ShapeDNA mixes rigid classes, whose members barely differ, with categories whose members
differ far more than poses do. Our collections have no such class, so this set makes them:
each class is one object of ``SPREAD_CLASSES``, and every mesh of it is stretched about its
centroid along three random orthogonal axes by factors ``exp(s z)`` (``z`` standard normal,
seeded), with a spread ``s`` of its class from 0 (poses only) to 0.3 (members up to about
twice as long as each other in some direction, as different cups are). Three FAUST
subjects of different spreads share one body type, so they are also hard to tell apart.
These meshes are *derived* copies and are written to the output folder (never into the
repository; the collections' licences forbid redistributing them):

    python benchmarks/categories.py --spread -o /tmp/spread/labels.csv

``rmvm evaluate /tmp/spread/labels.csv --methods rmvm,shapedna,hks,wks`` then runs on it
(figures in ``experiments/RESULTS.md``, "Spread categories").
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import Counter
from pathlib import Path

#: category -> (collection folder, source label, faust-style cap?) of each object.
CATEGORIES: dict[str, list[tuple[str, str]]] = {
    "people": [("faust_5k", f"{i:02d}") for i in range(10)]
    + [("tosca_5k", "david"), ("tosca_5k", "michael"), ("tosca_5k", "victoria")],
    "felines": [("tosca_5k", "cat"), ("sumner_deformation_transfer", "cat"),
                ("sumner_deformation_transfer", "lion")],
    "horses": [("tosca_5k", "horse"), ("sumner_deformation_transfer", "horse")],
    "canines": [("tosca_5k", "dog"), ("tosca_5k", "wolf")],
    "centaur": [("tosca_5k", "centaur")],
    "gorilla": [("tosca_hires", "gorilla")],
}
#: Spread collection: (collection folder, source label, spread ``s``, meshes kept).
SPREAD_CLASSES: list[tuple[str, str, float, int]] = [
    ("tosca_5k", "cat", 0.0, 10), ("tosca_5k", "dog", 0.05, 9), ("tosca_5k", "horse", 0.3, 8),
    ("tosca_5k", "centaur", 0.15, 6), ("tosca_5k", "victoria", 0.3, 10),
    ("tosca_5k", "michael", 0.0, 10), ("tosca_5k", "david", 0.15, 7),
    ("sumner_deformation_transfer", "cat", 0.3, 10),
    ("sumner_deformation_transfer", "lion", 0.05, 10),
    ("sumner_deformation_transfer", "horse", 0.15, 10),
    ("faust_5k", "00", 0.3, 10), ("faust_5k", "05", 0.0, 10), ("faust_5k", "09", 0.15, 10),
]
#: Poses kept per FAUST subject (ten subjects would otherwise make ``people`` a third of
#: the collection).
FAUST_PER_SUBJECT = 2


def category_rows(data: Path, per_object: int = 6,
                  faust_per_subject: int = FAUST_PER_SUBJECT) -> list[tuple[str, str, str]]:
    """``(absolute path, category, object)`` rows of the category collection.

    Parameters
    ----------
    data : Path
        The ``shared/data`` folder (each collection with its ``labels.csv``).
    per_object, faust_per_subject : int
        Poses kept per object (the first ones of the source manifest).

    Raises
    ------
    FileNotFoundError
        Naming the first source manifest that is missing.
    ValueError
        When an object has no mesh in its source manifest.
    """
    rows: list[tuple[str, str, str]] = []
    manifests: dict[str, list[dict[str, str]]] = {}
    for category, objects in CATEGORIES.items():
        for folder, label in objects:
            cap = faust_per_subject if folder.startswith("faust") else per_object
            members = _members(manifests, data, folder, label, cap)
            rows += [(str((data / folder / r["path"]).resolve()), category,
                      f"{folder}/{label}") for r in members]
    return rows


def _members(manifests: dict[str, list[dict[str, str]]], data: Path, folder: str,
             label: str, cap: int) -> list[dict[str, str]]:
    """The first ``cap`` rows labelled ``label`` of ``folder``'s manifest, read once into
    ``manifests``; FileNotFoundError / ValueError as :func:`category_rows` states."""
    if folder not in manifests:
        path = data / folder / "labels.csv"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: source manifest not found")
        with path.open(newline="") as fh:
            manifests[folder] = list(csv.DictReader(fh))
    members = [r for r in manifests[folder] if r["label"] == label][:cap]
    if not members:
        raise ValueError(f"{data / folder / 'labels.csv'}: no mesh labelled {label!r}")
    return members


def write_spread_collection(data: Path, out: Path, seed: int = 0
                            ) -> list[tuple[str, str, str]]:
    """Write the spread collection (see the module docstring) as PLY files beside ``out``
    and its ``path,label,spread`` manifest at ``out``; returns the rows.

    Parameters
    ----------
    data : Path
        The ``shared/data`` folder.
    out : Path
        The manifest to write (``labels.csv``); the meshes go into its folder.
    seed : int
        Of the stretches.

    Raises
    ------
    FileNotFoundError
        Naming the first source manifest that is missing.
    ValueError
        When an object has no mesh in its source manifest.
    """
    import numpy as np
    import trimesh
    from scipy.spatial.transform import Rotation

    from rmvm.mesh_io import load_mesh

    out.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    rows: list[tuple[str, str, str]] = []
    manifests: dict[str, list[dict[str, str]]] = {}
    for folder, label, spread, cap in SPREAD_CLASSES:
        name = f"{folder.split('_')[0]}-{label}"
        for r in _members(manifests, data, folder, label, cap):
            mesh = load_mesh(data / folder / r["path"])
            axes = Rotation.random(random_state=rng).as_matrix()
            factors = np.exp(spread * rng.standard_normal(3))
            v = (mesh.vertices - mesh.vertices.mean(axis=0)) @ axes @ np.diag(factors) @ axes.T
            file = out.parent / f"{name}_{Path(r['path']).stem}.ply"
            trimesh.Trimesh(v, mesh.faces, process=False).export(file)
            rows.append((file.name, name, f"{spread:g}"))
    with out.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["path", "label", "spread"])
        writer.writerows(rows)
    return rows


def write_manifest(rows: list[tuple[str, str, str]], out: Path) -> Path:
    """Write ``path,label,object`` rows as a manifest; returns ``out``."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["path", "label", "object"])
        writer.writerows(rows)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path,
                        default=Path(__file__).resolve().parents[2] / "shared" / "data")
    parser.add_argument("-o", "--out", type=Path, default=Path("categories") / "labels.csv")
    parser.add_argument("--per-object", type=int, default=6)
    parser.add_argument("--spread", action="store_true",
                        help="write the spread collection (derived meshes) instead")
    args = parser.parse_args()
    if args.spread:
        rows = write_spread_collection(args.data, args.out)
    else:
        rows = category_rows(args.data, args.per_object)
        write_manifest(rows, args.out)
    counts = Counter(label for _, label, _ in rows)
    print(f"{args.out}: {len(rows)} meshes, {len(counts)} categories: "
          + ", ".join(f"{k} {v}" for k, v in counts.items()))


if __name__ == "__main__":
    sys.exit(main())
