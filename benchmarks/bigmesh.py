"""Big meshes: reading a 1M-vertex mesh, ``--max-vertices``, and its effect on mAP -> bigmesh.md.

Stages (``--stages``, comma-separated):

- ``big``: a FAUST registration (``--mesh``, 5k vertices) subdivided by
  ``trimesh.remesh.subdivide`` (midpoint, x4 faces) up to at least ``--target`` vertices,
  each level written as binary PLY to a temporary folder. For every level: the time of
  :func:`rmvm.mesh_io.load_mesh` (in this process, median of 3), then ``rmvm spectrum
  LEVEL.ply --max-vertices N --no-cache`` in a subprocess under ``/usr/bin/time`` (wall
  time and peak resident memory of the whole command, start-up included). The baseline
  timed in the same run is the same command on the 5k-vertex original (no decimation).
- ``map``: ``rmvm evaluate tosca_hires/labels.csv --methods rmvm-eigenvalues
  --max-vertices N`` for each ``--limits`` value (``none``: full resolution), default
  preset otherwise, cold cache (a fresh ``RMVM_CACHE_DIR`` per value), serial: mAP,
  accuracy and wall time. The eigenvalue-only method keeps it cheap (no matching); the
  collection's meshes have 4k-28k vertices, so the limits below 28k decimate some of them.

    python benchmarks/bigmesh.py [--stages big,map] [--target 1000000]
                                 [--limits none,20000,10000,5000] [--out bigmesh.md]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh
from _record import ROOT, header

from rmvm.mesh_io import load_mesh

DATA = ROOT.parent / "shared" / "data"
MESH = DATA / "faust_5k" / "vtx_5k" / "tr_reg_000.off"
TOSCA = DATA / "tosca_hires" / "labels.csv"


def timed_command(argv: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """Wall seconds, peak RSS (MiB) and stdout of ``rmvm ARGV`` under ``/usr/bin/time``."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as tf:
        cmd = ["/usr/bin/time", "-o", tf.name, "-f", "%e %M",
               sys.executable, "-m", "rmvm", *argv]
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)} failed: {done.stderr[-2000:]}")
        wall, kib = Path(tf.name).read_text().split()[-2:]
    return float(wall), float(kib) / 1024.0, done.stdout


def stage_big(args: argparse.Namespace, env: dict[str, str]) -> list[str]:
    tm = trimesh.load(str(args.mesh), file_type="off", process=False, maintain_order=True)
    v, f = np.asarray(tm.vertices), np.asarray(tm.faces)
    out = [f"## 1M-vertex mesh through `rmvm spectrum --max-vertices {args.big_limit}`\n\n",
           f"Levels: `{args.mesh.name}` subdivided (midpoint, x4 faces) until at least "
           f"{args.target} vertices, written as binary PLY. `load_mesh`: median of 3 in "
           "this process. `rmvm spectrum` (one subprocess, `--no-cache`, start-up "
           "included): wall time and peak resident memory from `/usr/bin/time -f '%e %M'`; "
           "ratio: wall time / that of the same command on the original (timed in the same "
           "run, no decimation).\n\n",
           "| vertices | faces | PLY size (MiB) | load_mesh (s) | load per 1M vertices (s) "
           "| `rmvm spectrum` wall (s) | ratio | peak RSS (MiB) | spectrum vertices |\n",
           "|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n"]
    tmp = Path(tempfile.mkdtemp(prefix="rmvm-bigmesh-"))
    try:
        base_path = tmp / "level0.ply"
        trimesh.Trimesh(v, f, process=False).export(base_path)
        base_wall, _, _ = timed_command(["spectrum", str(base_path), "--no-cache", "--json"],
                                        env)
        level = 0
        while True:
            path = tmp / f"level{level}.ply"
            if level:
                v, f = trimesh.remesh.subdivide(v, f)
                trimesh.Trimesh(v, f, process=False).export(path)
            loads = []
            for _ in range(3):
                t0 = time.perf_counter()
                mesh = load_mesh(path)
                loads.append(time.perf_counter() - t0)
            del mesh
            load_s = statistics.median(loads)
            wall, rss, stdout = timed_command(
                ["spectrum", str(path), "--max-vertices", str(args.big_limit), "--no-cache",
                 "--json"], env)
            n_spec = json.loads(stdout)["spectra"][0]["n_vertices"]
            out.append(f"| {len(v)} | {len(f)} | {path.stat().st_size / 2**20:.1f} | "
                       f"{load_s:.2f} | {load_s / len(v) * 1e6:.2f} | {wall:.1f} | "
                       f"{wall / base_wall:.1f}x | {rss:.0f} | {n_spec} |\n")
            print(out[-1], end="", flush=True)
            if len(v) >= args.target:
                break
            level += 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out.append(f"\nBaseline: `rmvm spectrum` of the {args.mesh.name} original "
               f"({len(tm.vertices)} vertices, no decimation): {base_wall:.1f} s.\n\n")
    return out


def stage_map(args: argparse.Namespace, env: dict[str, str]) -> list[str]:
    out = ["## mAP against `--max-vertices` on tosca_hires\n\n",
           f"`rmvm evaluate {TOSCA.relative_to(ROOT.parent)} --methods rmvm-eigenvalues "
           "--max-vertices N --json` (default preset otherwise: 10 folds, seed 0), each N "
           "with a cold cache of its own, serial; the collection has 41 meshes of 4k-28k "
           "vertices. Wall time includes the spectra and the damage profiles of the "
           "default eigenvalue model; ratio: wall time / that of full resolution.\n\n",
           "| --max-vertices | meshes decimated | mAP | accuracy | wall (s) | ratio |\n",
           "|---|---:|---:|---:|---:|---:|\n"]
    sizes = [int(line.split(",")[3]) for line in TOSCA.read_text().splitlines()[1:]]
    rows = []
    for limit in args.limits.split(","):
        cache = Path(tempfile.mkdtemp(prefix="rmvm-bigmesh-cache-"))
        try:
            argv = ["evaluate", str(TOSCA), "--methods", "rmvm-eigenvalues", "--json",
                    "--no-progress", "--cache", str(cache)]
            if limit != "none":
                argv += ["--max-vertices", limit]
            wall, _, stdout = timed_command(argv, env)
        finally:
            shutil.rmtree(cache, ignore_errors=True)
        res = json.loads(stdout)
        n_dec = 0 if limit == "none" else sum(s > int(limit) for s in sizes)
        rows.append((limit, n_dec, res["map"], res["map_std"], res["accuracy"], wall))
        print(rows[-1], flush=True)
    full = rows[0][5]
    for limit, n_dec, m, ms, acc, wall in rows:
        out.append(f"| {limit} | {n_dec} of {len(sizes)} | {m:.2f} ± {ms:.2f} | {acc:.2f} | "
                   f"{wall:.0f} | {wall / full:.2f}x |\n")
    out.append("\n")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stages", default="big,map")
    ap.add_argument("--mesh", type=Path, default=MESH)
    ap.add_argument("--target", type=int, default=1_000_000)
    ap.add_argument("--big-limit", type=int, default=20000)
    ap.add_argument("--limits", default="none,20000,10000,5000")
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("bigmesh.md"))
    args = ap.parse_args()
    env = {**os.environ, "RMVM_CACHE_DIR": os.environ.get("RMVM_CACHE_DIR",
                                                          "/tmp/rmvm-cache-bigmesh")}
    parts = [header("rmvm on big meshes: --max-vertices")]
    stages = args.stages.split(",")
    if "big" in stages:
        parts += stage_big(args, env)
    if "map" in stages:
        parts += stage_map(args, env)
    args.out.write_text("".join(parts))
    print("".join(parts))


if __name__ == "__main__":
    main()
