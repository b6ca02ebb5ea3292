"""Presets: named sets of choices, overridden by explicit options."""

import inspect

import pytest

from rmvm.classifier import RMVMClassifier
from rmvm.cli import build_parser
from rmvm.cli._common import apply_preset
from rmvm.presets import PRESETS, preset
from rmvm.spectrum import DEFAULT_LAPLACIAN, DEFAULT_N_EIGS


def _args(*argv):
    args = build_parser().parse_args(["evaluate", "data.csv", *argv])
    apply_preset(args)
    return args


def test_default_preset_fills_unset_options():
    args = _args()
    for key, value in PRESETS["default"].items():
        assert getattr(args, key) == value


def test_paper_preset_is_the_papers_choices_and_explicit_options_win():
    args = _args("--preset", "paper")
    assert (args.laplacian, args.eigen_model, args.gamma_model, args.vector_weight) == (
        "belkin", "lognormal", "class", 1.0)
    assert args.t is None and args.rho is None  # the Belkin defaults: the authors' t, rho
    args = _args("--preset", "paper", "--laplacian", "cotangent", "-p", "30")
    assert (args.laplacian, args.n_eigs, args.eigen_model) == ("cotangent", 30, "lognormal")


def test_library_defaults_are_the_default_preset():
    params = inspect.signature(RMVMClassifier).parameters
    for key, value in PRESETS["default"].items():
        if key in params:
            assert params[key].default == value, key
    assert PRESETS["default"]["laplacian"] == DEFAULT_LAPLACIAN
    assert PRESETS["default"]["n_eigs"] == DEFAULT_N_EIGS


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown preset 'fast'"):
        preset("fast")
    assert preset("paper") == PRESETS["paper"] and preset("paper") is not PRESETS["paper"]
