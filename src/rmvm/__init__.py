"""rmvm: the Riemannian Metric Variation Model for deformable 3D shape analysis.

Data flows one way: mesh -> laplacian -> spectrum -> (stats, matching) -> model ->
classifier -> evaluation, with the command line (:mod:`rmvm.cli`) on top.
"""

from rmvm._errors import (
    DatasetError,
    MeshError,
    ModelFileError,
    RMVMError,
    SpectrumError,
)
from rmvm._version import __version__
from rmvm.batch import compute_spectra
from rmvm.cache import SpectrumCache
from rmvm.classifier import RMVMClassifier
from rmvm.datasets import Dataset, load_dataset
from rmvm.evaluation import evaluate
from rmvm.mesh import Mesh, mesh_from_arrays
from rmvm.mesh_io import as_mesh, load_mesh
from rmvm.persistence import load_model, save_model
from rmvm.spectrum import Spectrum, SpectrumSettings, compute_spectrum

__all__ = [
    "Dataset", "DatasetError", "Mesh", "MeshError", "ModelFileError", "RMVMClassifier",
    "RMVMError", "Spectrum", "SpectrumCache", "SpectrumError", "SpectrumSettings",
    "as_mesh", "compute_spectra",
    "compute_spectrum", "evaluate", "load_dataset", "load_mesh", "load_model",
    "mesh_from_arrays", "save_model", "__version__",
]
