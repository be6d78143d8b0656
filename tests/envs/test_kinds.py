"""The built-in kinds' one declaration (:data:`absmask_rl.envs.distractors.family.BUILT_IN`, what a
config is checked against before torch is imported) names the class that makes each kind, and
that class takes its name and options from it (``@declared``)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from absmask_rl.envs.distractors.family import BUILT_IN, KindSpec, kind_class, kind_spec
from absmask_rl.envs.distractors.kinds import Kind

CASES = [(block, name) for block, kinds in BUILT_IN.items() for name in kinds]


@pytest.mark.parametrize(("block", "name"), CASES)
def test_a_declaration_names_a_class_that_takes_it(block, name):
    declared = BUILT_IN[block][name]
    cls = declared.load()
    assert (
        issubclass(cls, Kind)
        and cls.name == name
        and KindSpec.of(cls)
        == KindSpec(declared.options, declared.text_options, declared.optional_options, cls)
    )
    assert set(cls.scaled) <= set(declared.options)


def test_an_import_path_and_an_unknown_name():
    spec = kind_spec("uncontrollable", "absmask_rl.envs.distractors.kinds.Gaussian")
    assert spec == KindSpec.of(kind_class("uncontrollable", "gaussian"))
    with pytest.raises(ValueError, match="distractors.uncontrollable='nope' is not a kind; allowed: "):
        kind_spec("uncontrollable", "nope")
    with pytest.raises(ValueError, match="is not a subclass of absmask_rl.envs.distractors.kinds.Kind"):
        kind_spec("controllable", "absmask_rl.envs.distractors.family.KindSpec")


def test_a_family_is_checked_without_torch():
    code = (
        "import sys; from absmask_rl.envs.distractors.family import check_distractors as c; "
        "c({'n_controllable': 1, 'n_uncontrollable': 1, 'uncontrollable': 'ou', 'mean_low': 1, "
        "'mean_high': 2, 'theta_low': 0.1, 'theta_high': 0.2, 'sigma': 0.1, 'weight_low': 0, "
        "'weight_high': None, 'bias_low': 1, 'bias_high': 2}); assert 'torch' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
