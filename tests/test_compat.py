"""Library internals in one checked place: no module but :mod:`absmask_rl.compat` names a private
attribute of TorchRL, tensordict, dm_control or torch, and that module checks its names at import.

A private name is found by what the libraries define: every ``_name`` (not a dunder) that one of
the library objects below has, read or overridden (``def _name``) anywhere in the package. The
hooks TorchRL documents for subclasses (an env's ``_step``, ``_reset`` and ``_set_seed``, a
transform's ``_apply_transform``, ``_call`` and ``_reset``; its ``"_reset"`` key) are its public
extension API and are not counted; a name of our own that one of the libraries also defines is
renamed, so that a reader never has to ask whose it is."""

from __future__ import annotations

import ast
import importlib
import inspect
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "absmask_rl"
LIBRARY_OBJECTS = (
    "torch",
    "torch.cpu",
    "torch.Tensor",
    "torch.nn.Module",
    "torch.optim.Adam",
    "torch.optim.Optimizer",
    "tensordict.TensorDict",
    "tensordict.TensorDictBase",
    "tensordict.nn.TensorDictModuleBase",
    "torchrl.objectives.LossModule",
    "torchrl.objectives.SACLoss",
    "torchrl.objectives.TD3Loss",
    "torchrl.objectives.ClipPPOLoss",
    "torchrl.envs.EnvBase",
    "torchrl.envs.Transform",
    "torchrl.envs.VecNormV2",
    "torchrl.collectors.Collector",
    "torchrl.data.LazyMemmapStorage",
    "torchrl.data.TensorDictReplayBuffer",
    "dm_control.suite",
    "dm_control.rl.control.Environment",
    "dm_control.suite.base.Task",
)


DOCUMENTED_HOOKS = {
    "_step",
    "_reset",
    "_set_seed",
    "_call",
    "_apply_transform",
    "_inv_apply_transform",
    "_inv_call",
}


# Private names a library sets on its instances (not found on its classes), and fused Adam's
# ``found_inf``, which it reads from the optimizer without documenting it.
INSTANCE_NAMES = {
    "_carrier",
    "_step_limit",
    "_random",
    "_var",
    "_loc",
    "_vmap_qnetworkN0",
    "_vmap_qvalue_network00",
    "_dynamo",
    "found_inf",
}


def _resolve(path: str) -> object:
    module, _, attr = path.rpartition(".")
    try:
        return importlib.import_module(path)
    except ImportError:
        return getattr(importlib.import_module(module), attr)


def library_private_names() -> set[str]:
    names: set[str] = set()
    for path in LIBRARY_OBJECTS:
        obj = _resolve(path)
        found = dir(obj)
        if inspect.isclass(obj):
            found = [n for klass in obj.__mro__ if klass is not object for n in vars(klass)]
        names |= {n for n in found if n.startswith("_") and not n.startswith("__")}
    return (names | INSTANCE_NAMES) - DOCUMENTED_HOOKS


def private_uses(path: Path, private: set[str]) -> list[str]:
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr in private:
            found.append(f"{path.relative_to(PACKAGE)}:{node.lineno} .{node.attr}")
        elif isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)) and item.name in private:
                    found.append(f"{path.relative_to(PACKAGE)}:{item.lineno} def {item.name}")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in private:
            found.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {node.value!r}")
    return found


def test_only_the_compat_module_names_library_internals() -> None:
    private = library_private_names()
    uses = [
        use
        for path in sorted(PACKAGE.rglob("*.py"))
        if path.name != "compat.py" or path.parent != PACKAGE
        for use in private_uses(path, private)
    ]
    assert not uses, "private names of the libraries outside absmask_rl/compat.py:\n" + "\n".join(uses)


def test_a_changed_library_name_fails_in_one_line_naming_the_version() -> None:
    from absmask_rl import compat

    class Library:
        def _hook(self, tensordict, shape): ...

    with pytest.raises(compat.CompatError, match=r"^torch \d[^\n]*has no .*_gone[^\n]*$"):
        compat.checked(Library, "_gone", "torch")
    with pytest.raises(compat.CompatError, match=r"takes \('tensordict', 'shape'\).*relies on \('td',\)"):
        compat.checked(Library, "_hook", "torch", ("td",))
    assert compat.checked(Library, "_hook", "torch", ("tensordict",)) is vars(Library)["_hook"]
