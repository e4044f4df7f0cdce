"""Hand-built stable-baselines3 model archives, to test the import without sb3 installed.

The layout follows what ``model.save()`` writes: a zip with a JSON ``data`` entry (values JSON
cannot hold appear as ``{":type:", ":serialized:", <readable fields>}``), ``policy.pth`` (a
torch-saved state dict) and ``_stable_baselines3_version``.
"""

from __future__ import annotations

import base64
import io
import json
import pickle
import zipfile

import numpy as np
import torch

from sarob_audit.integrations import abstract_observation_bounds


class FileMaker:
    """Unpickling this object creates ``path``: a payload that proves unpickling happened."""

    def __init__(self, path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (exec, (f"open({self.path!r}, 'w').close()",))


def pickled_entry(type_text: str, payload: bytes, **readable) -> dict:
    """A setting the way sb3 stores what JSON cannot hold."""
    return {":type:": type_text, ":serialized:": base64.b64encode(payload).decode(), **readable}


def torch_bytes(obj) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def mlp_tensors(prefix: str, sizes, seed: int) -> dict[str, torch.Tensor]:
    """Linear layers at Sequential indices 0, 2, 4, ... under ``prefix``."""
    gen = torch.Generator().manual_seed(seed)
    out = {}
    for j, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        out[f"{prefix}{2 * j}.weight"] = torch.randn(b, a, generator=gen)
        out[f"{prefix}{2 * j}.bias"] = torch.randn(b, generator=gen)
    return out


def dqn_tensors(sizes, seed: int = 0) -> dict[str, torch.Tensor]:
    online = mlp_tensors("q_net.q_net.", sizes, seed)
    target = {k.replace("q_net.", "q_net_target.", 1): v.clone() for k, v in online.items()}
    return {**online, **target}


def ppo_tensors(sizes, seed: int = 0, log_std: int | None = None) -> dict[str, torch.Tensor]:
    """PPO actor-critic tensors: policy_net hidden layers, action_net, value parts."""
    hidden = mlp_tensors("mlp_extractor.policy_net.", sizes[:-1], seed)
    gen = torch.Generator().manual_seed(seed + 1)
    out = {
        **hidden,
        **mlp_tensors("mlp_extractor.value_net.", sizes[:-1], seed + 2),
        "action_net.weight": torch.randn(sizes[-1], sizes[-2], generator=gen),
        "action_net.bias": torch.randn(sizes[-1], generator=gen),
        "value_net.weight": torch.randn(1, sizes[-2], generator=gen),
        "value_net.bias": torch.randn(1, generator=gen),
    }
    if log_std is not None:
        out["log_std"] = torch.zeros(log_std)
    return out


def box_entry(grid, payload: bytes) -> dict:
    """The observation_space entry sb3 writes for an AbstractionWrapper space of ``grid``."""
    low, high = abstract_observation_bounds(grid)
    return pickled_entry(
        "<class 'gymnasium.spaces.box.Box'>",
        payload,
        dtype="float32",
        _shape=[2 * grid.n],
        low=str(low),
        high=str(high),
    )


def base_data(
    algorithm: str,
    grid,
    action_type: str = "Discrete",
    policy_kwargs=None,
    payload: bytes | None = None,
) -> dict:
    """A ``data`` document with the settings the import reads.

    Every pickled setting carries ``payload`` (default: a harmless pickle of ``None``).
    """
    blob = pickle.dumps(None) if payload is None else payload
    module = (
        "stable_baselines3.dqn.policies"
        if algorithm == "DQN"
        else "stable_baselines3.common.policies"
    )
    data = {
        "policy_class": pickled_entry("<class 'abc.ABCMeta'>", blob, __module__=module),
        "policy_kwargs": {} if policy_kwargs is None else policy_kwargs,
        "num_timesteps": 100,
        "seed": 0,
        "learning_rate": 0.001,
        "gamma": 0.99,
        "observation_space": box_entry(grid, blob),
        "action_space": pickled_entry(
            f"<class 'gymnasium.spaces.{action_type.lower()}.{action_type}'>", blob
        ),
        "use_sde": False,
    }
    if algorithm == "DQN":
        data.update(exploration_rate=0.05, target_update_interval=1000)
    else:
        data.update(clip_range=pickled_entry("<class 'FloatSchedule'>", blob), n_epochs=10)
    return data


def write_zip(path, data: dict | bytes | None, policy: bytes | None, version: str = "2.9.2"):
    with zipfile.ZipFile(path, "w") as z:
        if data is not None:
            z.writestr("data", data if isinstance(data, bytes) else json.dumps(data))
        if policy is not None:
            z.writestr("policy.pth", policy)
        z.writestr("_stable_baselines3_version", version)
    return path


def numpy_mlp(layers, x: np.ndarray, activation) -> np.ndarray:
    """Reference forward pass of linear layers with ``activation`` between them (float64)."""
    h = x.astype(np.float64)
    for j, (w, b) in enumerate(layers):
        h = h @ w.double().numpy().T + b.double().numpy()
        if j < len(layers) - 1:
            h = activation(h)
    return h
