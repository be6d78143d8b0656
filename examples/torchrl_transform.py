"""The project's distractors on a plain TorchRL env, and its input mask in front of TorchRL's SAC.

Any TorchRL env whose observation is one ``"observation"`` vector works: a dm_control task through
TorchRL's ``DMControlEnv`` (``--task cartpole-balance``: its observation dict is concatenated) or
a Gymnasium one through ``GymEnv`` (``--task Pendulum-v1``). The ``Distractors`` transform appends
the inputs of a family of ``conf/distractors/`` (Eq. 3-4 for ``paper``); the mask gates what the
actor and the critics read, ``alpha * s`` for the loss that trains it and ``alpha.detach() * s``
for the other (Eq. 2). Run from the repository (it reads the presets under ``conf/``):

    python examples/torchrl_transform.py --task cartpole-balance --distractors paper --total-frames 20000
"""

from __future__ import annotations

import argparse
import re
from contextlib import nullcontext
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import CatTensors, Compose, DMControlEnv, DoubleToFloat, GymEnv, RewardSum, TransformedEnv
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from absmask_rl.envs import configure
from absmask_rl.envs.distractors.family import DistractorFamily
from absmask_rl.envs.distractors.transform import (
    Distractors,
    draw_parameters,
    input_labels,
    label_group,
    relevant_labels,
)
from absmask_rl.envs.tasks import task_spec
from absmask_rl.modules.mask import InputMask, MaskModule
from absmask_rl.modules.routing import routed

PRESETS = Path(__file__).resolve().parents[1] / "conf" / "distractors"
FAMILIES = sorted(path.stem for path in PRESETS.glob("*.yaml"))
NEEDS_THE_PROJECT_ENV = ("noisy_tv", "marginal")  # a second env / recorded task inputs: run.py builds them


def preset(name: str) -> dict:
    """A ``conf/distractors/<name>.yaml`` preset with its ``defaults`` (``paper``) merged in."""
    cfg = OmegaConf.load(PRESETS / f"{name}.yaml")
    bases = [preset(d) for d in cfg.pop("defaults", []) if d != "_self_"]
    return OmegaConf.to_container(OmegaConf.merge(*bases, cfg))


def make_env(task: str, distractors: str, seed: int) -> tuple[TransformedEnv, list[str]]:
    if re.search(r"-v\d+$", task):
        base, keys = GymEnv(task), ["observation"]
    else:
        domain, name = task.split("-", 1)
        base = DMControlEnv(domain, name)
        keys = list(base.observation_spec.keys())
    d = preset(distractors)
    family = DistractorFamily.from_config(d)
    if family.uncontrollable in NEEDS_THE_PROJECT_ENV or family.projection or family.reward_coupling:
        raise SystemExit(f"--distractors {distractors}: use run.py (this example appends the inputs only)")
    relevant = relevant_labels(base.observation_spec, keys)
    kinds = family.kinds(
        d["n_controllable"], d["n_uncontrollable"], base.action_spec.shape[-1], len(relevant)
    )
    parameters = draw_parameters(kinds, torch.Generator().manual_seed(seed))  # once per experiment
    transforms = [] if keys == ["observation"] else [CatTensors(keys, "observation")]
    transforms += [
        DoubleToFloat(),
        Distractors(kinds, parameters, torch.Generator().manual_seed(seed + 1)),
        RewardSum(),
    ]
    env = TransformedEnv(base, Compose(*transforms))
    env.set_seed(seed)
    return env, input_labels(relevant, kinds)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="cartpole-balance")
    p.add_argument("--distractors", default="paper", choices=FAMILIES, help="a preset of conf/distractors/")
    p.add_argument("--mask", default="critic", choices=["none", "critic", "actor"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--total-frames", type=int, default=20_000)
    args = p.parse_args()
    configure()  # as run.py does: a headless MuJoCo renderer without a display, before dm_control loads
    try:
        task_spec(args.task)  # the package's check of a task name: one line for a misspelt one
    except ValueError as e:
        p.error(str(e))
    torch.manual_seed(args.seed)
    env, labels = make_env(args.task, args.distractors, args.seed)
    n, n_act = len(labels), env.action_spec.shape[-1]

    mask = InputMask(n)  # phi = 0: every gate at 0.5
    actor_in = critic_in = "observation"
    actor_modules, critic_modules, fixed = [], [], nullcontext
    if args.mask != "none":
        r = routed(mask, args.mask)
        actor_in, critic_in, fixed = "actor_input", "critic_input", r.critic_fixed
        actor_modules, critic_modules = [MaskModule(r.actor, actor_in)], [MaskModule(r.critic, critic_in)]
    actor_net = nn.Sequential(MLP(out_features=2 * n_act, num_cells=[256, 256]), NormalParamExtractor())
    actor_modules.append(TensorDictModule(actor_net, [actor_in], ["loc", "scale"]))
    critic_modules.append(ValueOperator(MLP(out_features=1, num_cells=[256, 256]), [critic_in, "action"]))
    space = env.action_spec.space
    actor = ProbabilisticActor(
        TensorDictSequential(*actor_modules),
        in_keys=["loc", "scale"],
        spec=env.action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": space.low, "high": space.high},
        return_log_prob=True,
    )
    critic = TensorDictSequential(*critic_modules)
    with torch.no_grad():  # the lazy layers take their sizes from a short rollout
        critic(env.rollout(3, actor))
    # SACLoss keeps functional copies of the networks (two critics and their Polyak targets); the
    # mask is not among them, so every copy reads the one live mask.
    loss = SACLoss(actor, critic, num_qvalue_nets=2, loss_function="l2")
    loss.make_value_estimator(gamma=0.99)
    target = SoftUpdate(loss, tau=0.005)
    trains = {name: [] if args.mask == "none" else r.parameters(name) for name in ("actor", "critic")}
    opt_critic = torch.optim.Adam([*loss.qvalue_network_params.values(True, True), *trains["critic"]], 3e-4)
    opt_actor = torch.optim.Adam([*loss.actor_network_params.values(True, True), *trains["actor"]], 3e-4)
    opt_alpha = torch.optim.Adam([loss.log_alpha], 3e-4)

    start = min(1000, args.total_frames // 2)
    collector = Collector(
        env,
        actor,
        frames_per_batch=50,
        total_frames=args.total_frames,
        init_random_frames=start,
        auto_register_policy_transforms=False,
    )
    buffer = ReplayBuffer(storage=LazyTensorStorage(args.total_frames), batch_size=256)
    frames = 0
    for batch in collector:
        buffer.extend(batch.reshape(-1))
        frames += batch.numel()
        for ret in batch["next", "episode_reward"][batch["next", "done"]].tolist():
            print(f"frames {frames:7d}  episode return {ret:8.1f}", flush=True)
        if frames < start:
            continue
        for _ in range(batch.numel()):  # one update per frame
            sample = buffer.sample()
            q_loss, _ = loss.qvalue_v2_loss(sample)
            with fixed():  # the actor loss -Q(s, pi(s)) must not train the critic's mask
                pi_loss, info = loss.actor_loss(sample)
            alpha_loss = loss.alpha_loss(info["log_prob"])
            for opt in (opt_critic, opt_actor, opt_alpha):
                opt.zero_grad()
            (q_loss.mean() + pi_loss.mean() + alpha_loss.mean()).backward()
            for opt in (opt_critic, opt_actor, opt_alpha):
                opt.step()
            target.step()
    collector.shutdown()
    if args.mask != "none":
        alpha = mask.alpha().detach()[0]
        for group in dict.fromkeys(label_group(label) for label in labels):
            picked = [i for i, label in enumerate(labels) if label_group(label) == group]
            print(f"gates: {group:15s} mean alpha {alpha[picked].mean():.3f} over {len(picked)} inputs")


if __name__ == "__main__":
    main()
