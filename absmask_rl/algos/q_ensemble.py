"""The Q ensemble of TorchRL's ``SACLoss``/``TD3Loss`` as one batched call instead of ``vmap``.

TorchRL stacks the parameters of its ``num_qvalue_nets`` critics into one tensordict
(``qvalue_network_params``, leaves ``[num_q, K, in, out]`` for our seed-batched MLPs) and
evaluates them through one function per loss, built in ``LossModule._make_vmap``:
``SACLoss._vmap_qnetworkN0`` (one input for every Q net) and ``TD3Loss._vmap_qvalue_network00``
(one input per Q net, which TD3 always makes by expanding a single one). Both are
``torch.vmap`` over the Q-net dimension, whose batching rule for ``baddbmm`` runs the product
and the bias add as separate ops (one more elementwise pass per layer, forward and backward) and
which adds its own per-op dispatch; the elementwise tail and the bookkeeping of a
``batch_seeds=8`` SAC update took more time than its products (docs "Benchmarks").

:func:`ensemble_call` replaces those functions: the critic parameters go into the module as
they are (``[num_q, K, in, out]``), and :class:`~absmask_rl.modules.seed_batched.SeedBatchedMLP`
reads a leading Q-net dimension as more independent networks (``[num_q * K]``: one ``baddbmm``
with its bias per layer, one activation call). The mask in front of the critic is applied once,
as under ``vmap`` (its input is not batched over the Q nets). The result is a tensordict without
batch dimensions holding the ``[num_q, K, B, 1]`` values: TorchRL's losses only ``get`` them.
"""

from __future__ import annotations

from collections.abc import Callable

from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

EnsembleFn = Callable[[TensorDictBase, TensorDictBase], TensorDictBase]


def ensemble_call(network: TensorDictModuleBase, expanded_input: bool, vmapped: EnsembleFn) -> EnsembleFn:
    """``(tensordict, params) -> outputs`` of every Q net in one forward of ``network``.

    ``expanded_input``: the tensordict carries the Q-net dimension in front, each Q net's copy of
    one input (TD3Loss's ``expand``); it is evaluated once. Another per-Q-net input (never made by
    TorchRL's SAC or TD3 losses) falls back to ``vmapped``, TorchRL's own function.
    """
    in_keys = network.in_keys

    def call(tensordict: TensorDictBase, params: TensorDictBase) -> TensorDictBase:
        td = tensordict.select(*in_keys, strict=False)
        if expanded_input:
            leaves = list(td.values(True, True))
            if not all(x.stride(0) == 0 for x in leaves if x.shape[0] > 1):
                return vmapped(tensordict, params)
            td = td[0]
        # No batch dimensions: the outputs lead with the Q-net dimension the inputs do not have.
        td = TensorDict(dict(td.items()), batch_size=[], device=td.device)
        with params.to_module(network, preserve_module_state=False):
            return network(td)

    return call
