"""The methods an evaluation can compare, by name.

:data:`METHODS` maps a name to a factory; each factory imports the module of its method
(:mod:`rmvm.evaluation.methods` for RMVM, :mod:`rmvm.evaluation.baselines` for the
spectral descriptors, which import nothing from here) when it is called, so that the names
are known without importing the classifier and scikit-learn (``rmvm evaluate --help``
lists them). Adding a method: write its :class:`~rmvm.evaluation.methods.Method` subclass
in a module of its own and add a factory below.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rmvm.evaluation.methods import Method

__all__ = ["METHODS", "available_methods", "make_method", "make_methods"]


def _n_eigs(kw: dict[str, Any]) -> int:
    value = kw.get("n_eigs")
    return 20 if value is None else int(value)


def _rmvm(terms: str) -> Callable[..., Method]:
    """The factory of :class:`~rmvm.evaluation.methods.RMVMMethod` with ``terms``."""
    def make(**kw: Any) -> Method:
        from rmvm.evaluation.methods import RMVMMethod

        return RMVMMethod(**{**kw, "terms": terms})
    return make


def _shapedna(**kw: Any) -> Method:
    from rmvm.evaluation.baselines import ShapeDNA

    return ShapeDNA(n_eigs=_n_eigs(kw))


def _hks(**kw: Any) -> Method:
    from rmvm.evaluation.baselines import HKSDescriptor

    return HKSDescriptor(n_eigs=_n_eigs(kw))


def _wks(**kw: Any) -> Method:
    from rmvm.evaluation.baselines import WKSDescriptor

    return WKSDescriptor(n_eigs=_n_eigs(kw))


#: Method name -> factory taking RMVM classifier parameters (baselines ignore those they
#: do not use, except ``n_eigs``).
METHODS: dict[str, Callable[..., Method]] = {
    "rmvm": _rmvm("both"),
    "rmvm-eigenvalues": _rmvm("eigenvalues"),
    "rmvm-eigenvectors": _rmvm("eigenvectors"),
    "shapedna": _shapedna,
    "hks": _hks,
    "wks": _wks,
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
