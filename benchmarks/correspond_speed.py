r"""Seconds a pair of ``rmvm.correspond``, against an earlier rmvm in the same run.

For every ``--every``-th pair of each collection's ``test_pairs.txt``, both 60-eigenpair
spectra and ``rmvm.correspond`` (defaults, threads on every core) are timed, counted as
``dense_maps.py`` counts them: each mesh's spectrum is computed once and counted in every
pair it is in. With ``--before PYTHON`` (an interpreter with an earlier rmvm installed,
e.g. a second virtual environment), the two versions run in turns, ``--rounds`` times
each, each run a subprocess of this script; the record gives each version's median over
its rounds of the median seconds a pair, the ratio now / before, and whether the two
versions' maps are identical (a digest of every pair's map). The maps' errors are in
``dense_maps.md``.

    python benchmarks/correspond_speed.py --before /tmp/old-venv/bin/python \
        --before-label ae1b365 --out benchmarks/results/correspond_speed.md
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
COLLECTIONS = ("faust_5k", "tosca_5k")


def worker(data: Path, every: int) -> dict:
    """Time this interpreter's rmvm on the pairs; seconds a pair and a digest of the maps."""
    import rmvm
    from rmvm.correspondence import correspond
    from rmvm.mesh_io import load_mesh
    from rmvm.spectrum import compute_spectrum

    out: dict = {"rmvm": f"{rmvm.__version__} ({Path(rmvm.__file__).parent})"}
    for name in COLLECTIONS:
        folder = data / name
        pairs = [ln.split() for ln in (folder / "test_pairs.txt").read_text().splitlines()
                 if ln.strip()][::every]
        meshes: dict[str, tuple] = {}
        seconds, digest = [], hashlib.sha256()
        for a, b in pairs:
            for stem in (a, b):
                if stem not in meshes:
                    mesh = load_mesh(folder / "vtx_5k" / f"{stem}.off")
                    t0 = time.perf_counter()
                    spectrum = compute_spectrum(mesh, n_eigs=60)
                    meshes[stem] = (mesh, spectrum, time.perf_counter() - t0)
            (ma, sa, ta), (mb, sb, tb) = meshes[a], meshes[b]
            result = correspond(ma, mb, spectra=(sa, sb))
            seconds.append(result.seconds + ta + tb)
            digest.update(np.ascontiguousarray(result.map, dtype=np.int64).tobytes())
        out[name] = {"pairs": len(pairs), "median": float(np.median(seconds)),
                     "digest": digest.hexdigest()}
    return out


def run(python: str, args: argparse.Namespace) -> dict:
    """One worker run of ``python`` (a subprocess of this script)."""
    try:
        done = subprocess.run([python, __file__, "--worker", "--data", str(args.data),
                               "--every", str(args.every)], capture_output=True, text=True,
                              check=False)
    except OSError as exc:
        sys.exit(f"{python}: cannot run it: {exc.strerror}")
    if done.returncode:
        last = (done.stderr.strip().splitlines() or ["no message"])[-1]
        sys.exit(f"{python}: the worker failed: {last}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path(
        os.environ.get("RMVM_DATA", HERE.parents[1] / "shared" / "data")))
    ap.add_argument("--every", type=int, default=15, help="use every k-th pair")
    ap.add_argument("--rounds", type=int, default=2, help="runs of each version")
    ap.add_argument("--before", default=None, help="interpreter of the earlier rmvm")
    ap.add_argument("--before-label", default="before", help="its name in the record")
    ap.add_argument("--out", type=Path, default=None, help="write the record here")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.data, args.every)))
        return
    from _record import header

    top = header("correspond speed")  # the machine's load before the runs
    versions = [("now", sys.executable)]
    if args.before:
        versions.insert(0, (args.before_label, args.before))
    runs: dict[str, list[dict]] = {label: [] for label, _ in versions}
    for round_ in range(args.rounds):
        for label, python in versions:
            runs[label].append(run(python, args))
            print(f"  round {round_ + 1}, {label}: " + ", ".join(
                f"{name} {runs[label][-1][name]['median']:.2f} s" for name in COLLECTIONS),
                file=sys.stderr, flush=True)
    lines = [top,
             f"Pairs: every {args.every}th line of each collection's `test_pairs.txt`; "
             f"{args.rounds} runs of each version, in turns. Seconds a pair: median over "
             "the pairs (both spectra included), then median over the runs.\n\n"]
    lines += [f"- {label}: rmvm {runs[label][0]['rmvm']}\n" for label, _ in versions]
    lines.append("\n| collection | pairs | " + " | ".join(
        f"{label} (s/pair)" for label, _ in versions)
        + (" | ratio now / before | same maps |" if args.before else " |")
        + "\n|" + "---|" * (2 + len(versions) + (2 if args.before else 0)) + "\n")
    for name in COLLECTIONS:
        medians = {label: float(np.median([r[name]["median"] for r in runs[label]]))
                   for label, _ in versions}
        cells = [name, str(runs["now"][0][name]["pairs"]),
                 *(f"{medians[label]:.2f}" for label, _ in versions)]
        if args.before:
            digests = {r[name]["digest"] for rs in runs.values() for r in rs}
            cells += [f"{medians['now'] / medians[args.before_label]:.2f}x",
                      "yes" if len(digests) == 1 else "no"]
        lines.append("| " + " | ".join(cells) + " |\n")
    text = "".join(lines)
    sys.stdout.write(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
