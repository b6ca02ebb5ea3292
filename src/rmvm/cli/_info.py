"""``rmvm info``: versions, defaults, cache location."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from rmvm._version import __version__
from rmvm.cache import default_cache_dir
from rmvm.cli._common import EXIT_OK, out, out_json, output_args
from rmvm.laplacian import OPERATORS
from rmvm.matching import MATCHERS
from rmvm.parallel import available_cores
from rmvm.presets import PRESETS


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand of this module."""
    p = sub.add_parser("info", help="version, dependencies, defaults and cache location")
    output_args(p)
    p.set_defaults(func=cmd_info)


def cmd_info(args: argparse.Namespace) -> int:
    import scipy
    import sklearn
    import trimesh

    from rmvm.classifier import EXECUTION_PARAMS, RMVMClassifier

    info = {
        "rmvm": __version__, "python": sys.version.split()[0], "numpy": np.__version__,
        "scipy": scipy.__version__, "scikit-learn": sklearn.__version__,
        "trimesh": trimesh.__version__, "cache_dir": str(default_cache_dir()),
        "laplacians": sorted(OPERATORS), "matching": sorted(MATCHERS),
        "defaults": {k: v for k, v in RMVMClassifier().get_params().items()
                     if k not in EXECUTION_PARAMS},
        "presets": PRESETS,
        "jobs": available_cores(),  # the default of --jobs: the cores this process may use
    }
    if args.json:
        out_json(info)
    else:
        for k, v in info.items():
            out(f"{k:>13}: {v}\n")
    return EXIT_OK
