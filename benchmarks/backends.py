"""Backend benchmark: warm ``rmvm evaluate`` with local processes and with Dask -> backends.md.

Times the whole ``rmvm evaluate MANIFEST --cache DIR BACKEND --json --no-progress`` (10
folds, default preset) as a user runs it, in a subprocess, with a warm spectra cache: the
cache folder is filled (or checked) by one untimed run of the baseline first, then every
backend runs ``--repeats`` times, in turn with the others (so that a change in the
machine's load reaches all of them alike). The record gives each backend's median wall
time and its ratio to the median of the baseline (``--jobs 2``) timed in the same run, and
says whether every run gave the same results (mAP, accuracy, confusion matrix, per-class
AP, retrieval measures: compared exactly). The target (issue 16): ``--dask-local 2`` at
most 1.15x ``--jobs 2``.

``--before DIR`` also times the backends with the rmvm of another checkout (its ``src``
first on ``PYTHONPATH``, same interpreter and dependencies), e.g. a worktree of the
previous commit, as "before" rows.

    python benchmarks/backends.py [--manifest M] [--cache DIR] [--repeats 1]
                                  [--backends "--jobs 2;--dask-local 2"] [--before DIR]
                                  [--no-warm-up] [--out benchmarks/backends.md]

The cache folder is kept (``--cache``, default ``$RMVM_CACHE_DIR`` or a temporary folder):
filling it for faust_5k takes about 15 minutes on 2 cores, a warm run about 1-2 minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _record import ROOT, header

from rmvm.parallel import _LOCAL_SETTINGS

MANIFEST = ROOT.parent / "shared" / "data" / "faust_5k" / "labels.csv"
#: The fields of each result row that must agree across backends.
SAME = ("method", "test_set", "map", "accuracy", "confusion", "ap_per_class", "retrieval")


def run_once(manifest: Path, cache: Path, flags: list[str], env: dict[str, str]
             ) -> tuple[float, dict]:
    """Wall seconds and JSON output of one ``rmvm evaluate`` run (it must succeed)."""
    cmd = [sys.executable, "-m", "rmvm", "evaluate", str(manifest), "--cache", str(cache),
           *flags, "--json", "--no-progress"]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}): "
                         f"{done.stderr.strip()[-1000:]}")
    return wall, json.loads(done.stdout)


def load_average() -> tuple[float, float, float]:
    """The 1, 5 and 15 minute load averages (zeros where the system does not say)."""
    return os.getloadavg() if hasattr(os, "getloadavg") else (0.0, 0.0, 0.0)


def which_rmvm(env: dict[str, str]) -> str:
    """Where the interpreter finds rmvm under ``env`` (to check ``--before``)."""
    return subprocess.run([sys.executable, "-c", "import rmvm; print(rmvm.__file__)"],
                          env=env, check=True, capture_output=True, text=True).stdout.strip()


def results_of(out: dict) -> list[dict]:
    """The fields of every result row that must not depend on the backend."""
    return [{k: row.get(k) for k in SAME} for row in out["results"]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--manifest", type=Path, default=MANIFEST)
    ap.add_argument("--cache", type=Path, default=None,
                    help="spectra cache folder (kept; default $RMVM_CACHE_DIR or a temporary "
                    "folder)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--backends", default="--jobs 2;--dask-local 2",
                    help="';'-separated option sets, the first is the baseline")
    ap.add_argument("--before", type=Path, default=None,
                    help="another checkout whose src/ is timed as 'before'")
    ap.add_argument("--no-warm-up", action="store_true",
                    help="skip the untimed first run (the cache is known to be warm)")
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("backends.md"))
    args = ap.parse_args()

    title = header("rmvm backends: warm evaluation")  # the machine's load at the start
    load_start = load_average()
    backends = [b.strip() for b in args.backends.split(";") if b.strip()]
    env = dict(os.environ)
    envs = {"now": env}
    if args.before is not None:
        envs = {"before": {**env, "PYTHONPATH": str(args.before.resolve() / "src")}, **envs}
    where = {name: which_rmvm(e) for name, e in envs.items()}
    print("rmvm under test:", where, flush=True)
    tmp = None
    cache = args.cache or (Path(os.environ["RMVM_CACHE_DIR"]) if os.environ.get(
        "RMVM_CACHE_DIR") else None)
    if cache is None:
        tmp = tempfile.TemporaryDirectory(prefix="rmvm-backends-")
        cache = Path(tmp.name)
    t_start = time.perf_counter()
    warm: dict | None = None
    if not args.no_warm_up:
        warm_s, warm = run_once(args.manifest, cache, backends[0].split(), envs["now"])
        print(f"warm-up ({backends[0]}): {warm_s:.1f} s, {warm['n_cached']} of "
              f"{warm['n_meshes']} spectra from the cache", flush=True)
    expected = results_of(warm) if warm is not None else None
    times: dict[tuple[str, str], list[float]] = {}
    cached: dict[tuple[str, str], list[int]] = {}
    same = True
    for _ in range(args.repeats):
        for backend in backends:
            for version, e in envs.items():
                wall, out = run_once(args.manifest, cache, backend.split(), e)
                print(f"{version} {backend}: {wall:.1f} s", flush=True)
                times.setdefault((version, backend), []).append(wall)
                cached.setdefault((version, backend), []).append(out["n_cached"])
                expected = results_of(out) if expected is None else expected
                same = same and results_of(out) == expected
                warm = out if warm is None else warm
    assert warm is not None
    load_end = load_average()
    if tmp is not None:
        tmp.cleanup()

    manifest = (args.manifest.relative_to(ROOT.parent)
                if args.manifest.is_relative_to(ROOT.parent) else args.manifest)
    cores = os.cpu_count() or 1
    lines = [title]
    # Only the load at the start tells of other jobs: at the end the 1-minute average
    # is this benchmark's own (its runs keep every core busy).
    if load_start[0] > cores / 2:
        lines.append(f"**The machine was loaded**: load average {load_start[0]:.1f} at the "
                     f"start on {cores} cores (other jobs were running; "
                     f"{load_end[0]:.1f} at the end, this benchmark's own load included). "
                     "The seconds include waiting for them; the ratios to the baseline timed "
                     "in the same run are the steadier figures.\n\n")
    first = (f"one untimed `{backends[0]}` run first: {warm['n_cached']} of "
             f"{warm['n_meshes']} spectra were already cached" if not args.no_warm_up else
             "`--no-warm-up`: the cache was filled before, no untimed run")
    lines.append(f"`rmvm evaluate {manifest} --cache DIR BACKEND --json --no-progress` (10 "
                 "folds, default preset), each a fresh subprocess, with a warm cache "
                 f"({first}). Median wall time of "
                 f"{args.repeats} run(s) per backend, interleaved; ratio = median / median "
                 f"of `{backends[0]}` of the same rmvm in the same run. Target (issue 16): "
                 "`--dask-local 2` at most 1.15x `--jobs 2`. The wall time includes start-up "
                 "(imports; for Dask the local cluster's start, a few seconds).\n\n")
    if "before" in envs:
        lines.append(f"\"before\" is the rmvm of `{args.before}` ({where['before']}), "
                     "same interpreter and dependencies.\n\n")
    lines.append("| rmvm | backend | wall (s) | ratio | spectra from cache |\n"
                 "|---|---|---:|---:|---|\n")
    for version in envs:
        base = statistics.median(times[(version, backends[0])])
        for backend in backends:
            med = statistics.median(times[(version, backend)])
            hits = cached[(version, backend)]
            lines.append(f"| {version} | `{backend}` | {med:.1f} | {med / base:.2f}x | "
                         f"{min(hits)} of {warm['n_meshes']} |\n")
    lines.append("\nResults identical in every run (mAP, accuracy, confusion, per-class AP, "
                 "retrieval; exact): " + ("yes" if same else "**NO**") + ".\n\n")
    settings = ", ".join(f"`{k}` {v!r}" for k, v in _LOCAL_SETTINGS.items())
    lines.append("What changed for Dask (issue 16): `DaskBackend(local_workers=N)` starts its "
                 "workers without the `MALLOC_TRIM_THRESHOLD_` that Dask's nanny sets by "
                 "default (it made every array the matching allocates fresh memory from the "
                 "system: `experiments/RESULTS.md`, \"Dask workers: where the time went\"), "
                 f"and with fewer housekeeping wake-ups ({settings}: "
                 "`rmvm.parallel._LOCAL_SETTINGS`; `experiments/RESULTS.md`, \"Dask: what "
                 "the housekeeping costs\"); the fitting and scoring tasks get the spectra "
                 "and models as futures, each scattered once per run (`Backend.share`), "
                 "instead of a copy through the scheduler in every task.\n\n")
    lines.append(f"Total benchmark time: {time.perf_counter() - t_start:.0f} s.\n")
    text = "".join(lines)
    args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
