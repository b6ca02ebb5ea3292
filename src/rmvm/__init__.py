"""rmvm: the Riemannian Metric Variation Model for deformable 3D shape analysis.

Data flows one way: mesh -> laplacian -> spectrum -> (stats, matching) -> model ->
classifier -> evaluation, with the command line (:mod:`rmvm.cli`) on top.

The public names below are imported on first use (PEP 562 module ``__getattr__``), so that
``import rmvm`` (and the command line, which imports it first) does not pay for
scikit-learn, trimesh and the evaluation code it may not need; ``from rmvm import X`` and
``rmvm.X`` work as usual.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from rmvm._errors import (
    DatasetError,
    MeshError,
    ModelFileError,
    RMVMError,
    SpectrumError,
)
from rmvm._version import __version__

if TYPE_CHECKING:
    from rmvm.batch import compute_spectra
    from rmvm.cache import SpectrumCache
    from rmvm.classifier import RMVMClassifier
    from rmvm.correspondence import Correspondence, correspond
    from rmvm.damage import damage_profiles
    from rmvm.datasets import Dataset, load_dataset
    from rmvm.evaluation import evaluate
    from rmvm.explanation import Explanation, explain
    from rmvm.mesh import Mesh, mesh_from_arrays
    from rmvm.mesh_io import as_mesh, load_mesh
    from rmvm.persistence import load_model, save_model
    from rmvm.spectrum import Spectrum, SpectrumSettings, compute_spectrum

__all__ = [
    "Correspondence", "Dataset", "DatasetError", "Explanation", "Mesh", "MeshError",
    "ModelFileError",
    "RMVMClassifier", "RMVMError", "Spectrum", "SpectrumCache", "SpectrumError", "SpectrumSettings",
    "as_mesh", "compute_spectra", "correspond", "damage_profiles", "explain",
    "compute_spectrum", "evaluate", "load_dataset", "load_mesh", "load_model",
    "mesh_from_arrays", "save_model", "__version__",
]

#: Public name -> the module that defines it (imported by :func:`__getattr__`).
_LAZY = {
    "compute_spectra": "rmvm.batch", "damage_profiles": "rmvm.damage",
    "SpectrumCache": "rmvm.cache",
    "RMVMClassifier": "rmvm.classifier", "Dataset": "rmvm.datasets",
    "Correspondence": "rmvm.correspondence", "correspond": "rmvm.correspondence",
    "Explanation": "rmvm.explanation", "explain": "rmvm.explanation",
    "load_dataset": "rmvm.datasets", "evaluate": "rmvm.evaluation", "Mesh": "rmvm.mesh",
    "mesh_from_arrays": "rmvm.mesh", "load_mesh": "rmvm.mesh_io", "as_mesh": "rmvm.mesh_io",
    "load_model": "rmvm.persistence", "save_model": "rmvm.persistence",
    "Spectrum": "rmvm.spectrum", "SpectrumSettings": "rmvm.spectrum",
    "compute_spectrum": "rmvm.spectrum",
}


def __getattr__(name: str) -> Any:
    """Import a public name of :data:`_LAZY` on first access (then cached as a global)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rmvm' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
