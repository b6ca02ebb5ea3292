"""The methods an evaluation can compare, by name.

:data:`METHODS` maps a name to a factory; it imports the modules of the built-in methods
(:mod:`rmvm.evaluation.methods` for RMVM, :mod:`rmvm.evaluation.baselines` for the
spectral descriptors), which import nothing from here. Adding a method: write its
:class:`~rmvm.evaluation.methods.Method` subclass in a module of its own and add a factory
below.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from rmvm.evaluation.baselines import HKSDescriptor, ShapeDNA, WKSDescriptor
from rmvm.evaluation.methods import Method, RMVMMethod

__all__ = ["METHODS", "available_methods", "make_method", "make_methods"]


def _n_eigs(kw: dict) -> int:
    value = kw.get("n_eigs")
    return 20 if value is None else int(value)


#: Method name -> factory taking RMVM classifier parameters (baselines ignore those they
#: do not use, except ``n_eigs``).
METHODS: dict[str, Callable[..., Method]] = {
    "rmvm": lambda **kw: RMVMMethod(**{**kw, "terms": "both"}),
    "rmvm-eigenvalues": lambda **kw: RMVMMethod(**{**kw, "terms": "eigenvalues"}),
    "rmvm-eigenvectors": lambda **kw: RMVMMethod(**{**kw, "terms": "eigenvectors"}),
    "shapedna": lambda **kw: ShapeDNA(n_eigs=_n_eigs(kw)),
    "hks": lambda **kw: HKSDescriptor(n_eigs=_n_eigs(kw)),
    "wks": lambda **kw: WKSDescriptor(n_eigs=_n_eigs(kw)),
}


def make_method(name: str, **params: object) -> Method:
    """Instantiate a registered method; ``ValueError`` lists the names for an unknown one."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose from {', '.join(sorted(METHODS))}")
    return METHODS[name](**params)


def make_methods(names: Iterable[str], **params: object) -> dict[str, Method]:
    """One method per distinct name (first occurrence order), all with ``params``.

    ``params`` are :class:`~rmvm.classifier.RMVMClassifier` parameters; ``terms`` is
    dropped (each RMVM name sets its own).

    Raises
    ------
    ValueError
        For an unknown name (see :func:`make_method`).
    """
    kw = {k: v for k, v in params.items() if k != "terms"}
    return {n: make_method(n, **kw) for n in dict.fromkeys(names)}


def available_methods() -> list[str]:
    """Registered method names."""
    return sorted(METHODS)
