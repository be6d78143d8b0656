"""Names for every entry of a Gymnasium MuJoCo observation, ``relevant:<key>[<name>]``.

Why: gate figures, the probe and the AUROC read an input by its label, so a Gymnasium task's
inputs get names as informative as DMC's ``relevant:<key>[i]``. Gymnasium's v5 MuJoCo envs
describe their observation in ``observation_structure`` (sizes of ``qpos``, ``qvel``,
``cinert``...); the entries are named after the model's joints, degrees of freedom, bodies and
tendons (``relevant:qpos[thigh_joint]``, ``relevant:cfrc_ext[torso.3]``). The three v5 envs
without one (Reacher, Pusher, InvertedDoublePendulum) follow their documented observation
tables. Anything else is ``relevant:observation[i]``.
"""

from __future__ import annotations

import mujoco
import numpy as np

# (key, names from, first, size): the observation tables of Gymnasium's docs for v5.
_DOCUMENTED = {
    "Reacher": [
        ("cos_qpos", "joint", 0, 2),
        ("sin_qpos", "joint", 0, 2),
        ("qpos", "joint", 2, 2),
        ("qvel", "dof", 0, 2),
        ("fingertip_minus_target", "xyz", 0, 2),
    ],
    "Pusher": [
        ("qpos", "joint", 0, 7),
        ("qvel", "dof", 0, 7),
        ("tips_arm", "xyz", 0, 3),
        ("object", "xyz", 0, 3),
        ("goal", "xyz", 0, 3),
    ],
    "InvertedDoublePendulum": [
        ("qpos", "joint", 0, 1),
        ("sin_qpos", "joint", 1, 2),
        ("cos_qpos", "joint", 1, 2),
        ("qvel", "dof", 0, 3),
        ("qfrc_constraint", "dof", 0, 1),
    ],
}
_BODY_COMPONENTS = {"cinert": 10, "cvel": 6, "cfrc_ext": 6}


def _names(model: mujoco.MjModel, kind: int, count: int) -> list[str]:
    return [mujoco.mj_id2name(model, kind, i) or str(i) for i in range(count)]


def _per_coordinate(model: mujoco.MjModel, address: np.ndarray, total: int) -> list[str]:
    """One name per qpos (``address = jnt_qposadr``) or dof entry: the joint's, ``.c`` for
    joints with several coordinates (a free joint's 7 positions, 6 velocities)."""
    joints = _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt)
    ends = [*address[1:], total]
    out = []
    for name, start, end in zip(joints, address, ends, strict=True):
        out += [name] if end - start == 1 else [f"{name}.{c}" for c in range(end - start)]
    return out


def _entries(model: mujoco.MjModel, source: str, first: int, size: int) -> list[str] | None:
    if source == "joint":
        names = _per_coordinate(model, model.jnt_qposadr, model.nq)
    elif source == "dof":
        names = _per_coordinate(model, model.jnt_dofadr, model.nv)
    elif source == "xyz":
        names = ["x", "y", "z"]
    elif source in _BODY_COMPONENTS:
        c = _BODY_COMPONENTS[source]
        bodies = _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)[1:]  # not the world body
        names = [f"{b}.{i}" for b in bodies for i in range(c)]
    elif source == "tendon":
        names = _names(model, mujoco.mjtObj.mjOBJ_TENDON, model.ntendon)
    else:
        return None
    picked = names[first : first + size]
    return picked if len(picked) == size else None


def _structured(structure: dict[str, int], model: mujoco.MjModel) -> list[tuple[str, str, int, int]]:
    """``observation_structure`` as (key, names from, first, size)."""
    skipped = int(structure.get("skipped_qpos", 0))
    parts = []
    for key, size in structure.items():
        size = int(size)
        if key == "skipped_qpos" or size == 0:
            continue
        if key == "qpos":
            parts.append((key, "joint", skipped, size))
        elif key in ("qvel", "qfrc_actuator"):
            parts.append((key, "dof", model.nv - size, size))  # the last ``size`` dofs
        elif key in _BODY_COMPONENTS:
            parts.append((key, key, 0, size))
        elif key.startswith("ten_"):
            parts.append((key, "tendon", 0, size))
        else:
            parts.append((key, "index", 0, size))
    return parts


def gym_labels(env_id: str, unwrapped: object, obs_dim: int) -> list[str]:
    """``obs_dim`` labels for the Gymnasium env ``env_id`` (``unwrapped``: its unwrapped env)."""
    model = getattr(unwrapped, "model", None)
    structure = getattr(unwrapped, "observation_structure", None)
    base = env_id.split(":")[-1].split("-v")[0]
    if model is None:
        parts = None
    elif structure is not None:
        parts = _structured(structure, model)
    else:
        parts = _DOCUMENTED.get(base)
    labels: list[str] = []
    for key, source, first, size in parts or ():
        names = _entries(model, source, first, size) or [str(i) for i in range(size)]
        labels += [f"relevant:{key}[{n}]" for n in names]
    if len(labels) != obs_dim or len(set(labels)) != obs_dim:
        return [f"relevant:observation[{i}]" for i in range(obs_dim)]
    return labels
