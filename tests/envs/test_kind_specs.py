"""The built-in kinds' declarations (:mod:`absmask_rl.envs.kind_specs`, what a config is checked
against before torch is imported) are the kinds' own, and name the classes that make them."""

from __future__ import annotations

import pytest

from absmask_rl.envs.distractor_kinds import BLOCKS, Kind, kind_class
from absmask_rl.envs.kind_specs import BUILT_IN, KindSpec, kind_spec

CASES = [(block, name) for block, kinds in BUILT_IN.items() for name in kinds]


def test_every_built_in_kind_is_declared():
    assert {b: sorted(k) for b, k in BUILT_IN.items()} == {b: sorted(k) for b, k in BLOCKS.items()}


@pytest.mark.parametrize(("block", "name"), CASES)
def test_a_declaration_is_its_class_s(block, name):
    declared = BUILT_IN[block][name]
    cls = declared.load()
    assert cls is BLOCKS[block][name] and cls.name == name and issubclass(cls, Kind)
    assert (declared.options, declared.text_options, declared.optional_options) == (
        cls.options,
        cls.text_options,
        cls.optional_options,
    )


def test_an_import_path_and_an_unknown_name():
    spec = kind_spec("uncontrollable", "absmask_rl.envs.distractor_kinds.Gaussian")
    assert spec == KindSpec.of(kind_class("uncontrollable", "gaussian"))
    with pytest.raises(ValueError, match="distractors.uncontrollable='nope' is not a kind; allowed: "):
        kind_spec("uncontrollable", "nope")
    with pytest.raises(ValueError, match="is not a subclass of absmask_rl.envs.distractor_kinds.Kind"):
        kind_spec("controllable", "absmask_rl.envs.kind_specs.KindSpec")
