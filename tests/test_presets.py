"""Presets: named sets of choices over the classifier's defaults, overridden by explicit options."""

import pytest

from rmvm.classifier import RMVMClassifier
from rmvm.cli import build_parser
from rmvm.cli._common import CommandError, apply_preset, classifier_from_args, settings_from_args
from rmvm.presets import DEFAULTS, PRESETS, preset, preset_params
from rmvm.spectrum import SpectrumSettings

#: The best measured choices, which the defaults are.
BEST = {"laplacian": "cotangent", "n_eigs": 20, "eigen_model": "damage", "gamma_model": "pooled",
        "vector_weight": "auto", "matching": "refined", "n_samples": 300, "damage_copies": 32}
#: Defaults of the damage model that no option sets (experiments/RESULTS.md, "Damaged meshes"
#: and "Damage profiles at the resolution of the spectra").
DAMAGE = {"damage_vertices": 0, "damage_bandwidth": 4.0, "damage_weight": 0.5}


def _args(*argv):
    args = build_parser().parse_args(["evaluate", "data.csv", *argv])
    apply_preset(args)
    return args


def test_default_preset_fills_unset_options():
    args = _args()
    for key, value in BEST.items():
        assert getattr(args, key) == value
    assert args.shrinkage is None and args.t is None and args.rho is None


def test_paper_preset_is_the_papers_choices_and_explicit_options_win():
    args = _args("--preset", "paper")
    assert (args.laplacian, args.eigen_model, args.gamma_model, args.vector_weight) == (
        "belkin", "lognormal", "class", 1.0)
    assert (args.n_eigs, args.matching, args.n_samples) == (20, "sampled", 300)
    assert args.t is None and args.rho is None  # the Belkin defaults: the authors' t, rho
    assert args.fill_holes is False  # G&T fill no holes (and a filled cut can disconnect
    # the Belkin operator: test_spectrum's test of the paper preset on a cut mesh)
    args = _args("--preset", "paper", "--laplacian", "cotangent", "-p", "30")
    assert (args.laplacian, args.n_eigs, args.eigen_model) == ("cotangent", 30, "lognormal")


def test_the_defaults_are_the_default_preset_and_the_spectrum_settings():
    assert PRESETS["default"] == {}  # the defaults themselves, not restated
    defaults = RMVMClassifier().get_params()
    assert preset_params() == preset_params("default") == defaults
    assert list(preset_params()) == list(defaults)  # in the same order too
    assert {k: defaults[k] for k in BEST} == BEST
    assert {k: defaults[k] for k in DAMAGE} == DAMAGE
    assert RMVMClassifier().spectrum_settings() == SpectrumSettings()
    for key in ("laplacian", "n_eigs"):
        assert defaults[key] == getattr(SpectrumSettings(), key)


def test_preset_params_applies_a_preset_under_explicit_values():
    paper = preset_params("paper")
    assert {k: paper[k] for k in BEST} == {
        "laplacian": "belkin", "n_eigs": 20, "eigen_model": "lognormal", "gamma_model": "class",
        "vector_weight": 1.0, "matching": "sampled", "n_samples": 300, "damage_copies": 32}
    assert set(paper) == set(RMVMClassifier().get_params())
    mine = preset_params("paper", laplacian="cotangent", n_eigs=30, shrinkage=None,
                         laplacian_params={"t": 1e-3})
    assert (mine["laplacian"], mine["n_eigs"], mine["eigen_model"], mine["shrinkage"]) == (
        "cotangent", 30, "lognormal", None)
    clf = RMVMClassifier(**preset_params("paper", n_eigs=12, laplacian_params={"rho": 2.0}))
    assert clf.spectrum_settings() == SpectrumSettings("belkin", 12, {"rho": 2.0},
                                                       fill_holes=False)
    with pytest.raises(ValueError, match="not RMVMClassifier parameters: n_eig"):
        preset_params("paper", n_eig=30)
    with pytest.raises(ValueError, match="unknown preset 'fast'"):
        preset_params("fast")


def test_cli_builds_the_classifier_and_its_settings_from_the_preset():
    args = _args("--preset", "paper", "--t", "0.01", "--rho", "2", "--shrinkage", "0.3")
    clf = classifier_from_args(args)
    assert (clf.laplacian, clf.laplacian_params, clf.eigen_model, clf.shrinkage) == (
        "belkin", {"t": 0.01, "rho": 2.0}, "lognormal", 0.3)
    assert settings_from_args(args) == clf.spectrum_settings() == SpectrumSettings(
        "belkin", 20, {"rho": 2.0, "t": 0.01}, fill_holes=False)
    args = _args("--no-correspondence", "-p", "12")
    clf = classifier_from_args(args)
    assert clf.get_params() == {**preset_params(n_eigs=12, correspondence=False),
                                "backend": clf.backend}
    assert settings_from_args(args) == SpectrumSettings(n_eigs=12)
    with pytest.raises(CommandError, match="apply to the belkin operators"):
        settings_from_args(_args("--t", "0.01"))
    with pytest.raises(CommandError, match="apply to the belkin operators"):
        classifier_from_args(_args("--t", "0.01"))
    with pytest.raises(CommandError, match="belkin-geodesic only"):
        settings_from_args(_args("--preset", "paper", "--kernel-distance", "graph"))


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown preset 'fast'"):
        preset("fast")
    assert preset("paper") == PRESETS["paper"] and preset("paper") is not PRESETS["paper"]


def test_plain_data_defaults_are_the_classifier_signature():
    """:data:`DEFAULTS` restates the signature of ``RMVMClassifier`` (for the command line,
    which must not import it): same names in the same order, same values and types."""
    import inspect

    signature = inspect.signature(RMVMClassifier).parameters
    assert list(DEFAULTS) == list(signature)
    for name, parameter in signature.items():
        assert DEFAULTS[name] == parameter.default, name
        assert type(DEFAULTS[name]) is type(parameter.default), name
    with pytest.raises(TypeError):
        DEFAULTS["n_eigs"] = 3  # type: ignore[index]
