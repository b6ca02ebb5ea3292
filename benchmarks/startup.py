"""Start-up benchmark: wall time of short ``rmvm`` commands -> startup.md.

Each command runs ``--repeats`` times (default 5) as a fresh subprocess, in turn with the
others (so that a change in the machine's load reaches all of them alike); the record gives
the median wall time of each and its ratio to the baseline ``python -c "import numpy,
scipy.sparse"`` timed in the same run. The targets (issue 16): ``rmvm --help`` within 2x
of the baseline, ``rmvm check`` of one 5k-vertex mesh under 1.5 s.

``--before DIR`` also times the same commands with the rmvm of another checkout (its
``src`` first on ``PYTHONPATH``, same interpreter and dependencies), e.g. a worktree of the
previous commit, as the "before" column.

The runs write and use ``.pyc`` files (``PYTHONDONTWRITEBYTECODE`` is removed from their
environment), as an installed package has them: otherwise every run compiles the rmvm
sources again. The record says when the machine was loaded (a load average of more than
half the cores at the start or the end): the seconds then include waiting for the other
jobs, and the ratios to the baseline of the same run tell more.

    python benchmarks/startup.py [--repeats 5] [--mesh PATH] [--before DIR] [--out startup.md]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from _record import ROOT, header

MESH = ROOT.parent / "shared" / "data" / "faust_5k" / "vtx_5k" / "tr_reg_000.off"

#: name -> argv after the interpreter; ``{mesh}`` is replaced by ``--mesh``.
COMMANDS: dict[str, list[str]] = {
    "baseline: import numpy, scipy.sparse": ["-c", "import numpy, scipy.sparse"],
    "import rmvm": ["-c", "import rmvm"],
    "rmvm --help": ["-m", "rmvm", "--help"],
    "rmvm check MESH --no-spectrum": ["-m", "rmvm", "check", "{mesh}", "--no-spectrum"],
    "rmvm check MESH": ["-m", "rmvm", "check", "{mesh}"],
    "rmvm spectrum --help": ["-m", "rmvm", "spectrum", "--help"],
    "rmvm evaluate --help": ["-m", "rmvm", "evaluate", "--help"],
    "for scale: import sklearn.base": ["-c", "import sklearn.base"],
}


def run_once(argv: list[str], env: dict[str, str]) -> float:
    """Wall seconds of one subprocess run (its output discarded; it must succeed)."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *argv], env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def load_average() -> tuple[float, float, float]:
    """The 1, 5 and 15 minute load averages (zeros where the system does not say)."""
    return os.getloadavg() if hasattr(os, "getloadavg") else (0.0, 0.0, 0.0)


def which_rmvm(env: dict[str, str]) -> str:
    """Where the interpreter finds rmvm under ``env`` (to check ``--before``)."""
    return subprocess.run([sys.executable, "-c", "import rmvm; print(rmvm.__file__)"],
                          env=env, check=True, capture_output=True, text=True).stdout.strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--mesh", type=Path, default=MESH)
    ap.add_argument("--before", type=Path, default=None,
                    help="another checkout whose src/ is timed as 'before'")
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("startup.md"))
    args = ap.parse_args()

    title = header("rmvm start-up")  # the machine's load at the start
    load_start = load_average()
    base_env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    base_env["RMVM_CACHE_DIR"] = os.environ.get("RMVM_CACHE_DIR", "/tmp/rmvm-cache-startup")
    envs = {"now": base_env}
    if args.before is not None:
        envs["before"] = {**base_env, "PYTHONPATH": str(args.before.resolve() / "src")}
    where = {name: which_rmvm(env) for name, env in envs.items()}
    print("rmvm under test:", where)
    argvs = {name: [a.replace("{mesh}", str(args.mesh)) for a in argv]
             for name, argv in COMMANDS.items()}
    times: dict[tuple[str, str], list[float]] = {}
    for name in argvs:  # warm-up: file system caches, .pyc files
        for version, env in envs.items():
            run_once(argvs[name], env)
    for _ in range(args.repeats):
        for name, argv in argvs.items():
            for version, env in envs.items():
                times.setdefault((version, name), []).append(run_once(argv, env))

    load_end = load_average()

    base_name = next(iter(COMMANDS))
    mesh = (args.mesh.relative_to(ROOT.parent) if args.mesh.is_relative_to(ROOT.parent)
            else args.mesh)
    lines = [title]
    cores = os.cpu_count() or 1
    if max(load_start[0], load_end[0]) > cores / 2:
        lines.append(f"**The machine was loaded**: load average {load_start[0]:.1f} at the "
                     f"start and {load_end[0]:.1f} at the end on {cores} cores (other jobs "
                     "were running). The seconds include waiting for them; the ratios to the "
                     "baseline timed in the same run are the steadier figures.\n\n")
    lines.append(f"Median wall time of {args.repeats} runs of each command as a fresh "
                 "subprocess (after one warm-up run), interleaved; ratio = median / median of "
                 "the baseline `python -c \"import numpy, scipy.sparse\"` timed in the same "
                 f"run. MESH = `{mesh}`. Targets (issue 16): `rmvm --help` at most 2x the "
                 "baseline, `rmvm check MESH` under 1.5 s. The runs use `.pyc` files, as an "
                 "installed package does.\n\n")
    if "before" in envs:
        lines.append(f"\"before\" is the rmvm of `{args.before}` ({where['before']}), "
                     "same interpreter and dependencies.\n\n")
        lines.append("| command | before (s) | ratio | now (s) | ratio |\n"
                     "|---|---:|---:|---:|---:|\n")
    else:
        lines.append("| command | median (s) | ratio |\n|---|---:|---:|\n")
    for name in COMMANDS:
        row = [f"`{name}`" if not name.startswith(("baseline", "for scale")) else name]
        for version in envs if "before" not in envs else ("before", "now"):
            med = statistics.median(times[(version, name)])
            base = statistics.median(times[(version, base_name)])
            row += [f"{med:.2f}", f"{med / base:.2f}x"]
        lines.append("| " + " | ".join(row) + " |\n")
    lines.append("\nWhat start-up costs, and what is imported when: `python -X importtime -m "
                 "rmvm --help 2>imp.txt`. The command line imports scikit-learn (through "
                 "the classifier), trimesh, matplotlib and dask only in the commands that "
                 "use them; the help texts read the preset defaults from plain data "
                 "(`rmvm.presets.DEFAULTS`). `tests/cli/test_cli_startup.py` checks that "
                 "`import rmvm.cli`, every `rmvm [COMMAND] --help` and `rmvm check` import "
                 "none of them.\n")
    text = "".join(lines)
    args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
