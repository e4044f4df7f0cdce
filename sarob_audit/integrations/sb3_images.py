"""Stable-baselines3 ``CnnPolicy`` DQN and PPO models trained on the image layer's output.

Train with :class:`ImageAbstractionWrapper` observations: the layer's ``(2C, H, W)`` cell bounds
times ``1/256`` (a power of two, so exact), float32 in ``[0, 1]``, and
``policy_kwargs=dict(normalize_images=False)`` (sb3 would otherwise divide by 255 again). The
import maps sb3's ``NatureCNN`` onto the ``cnn`` architecture with ``input_scale = 1/256``, so the
imported policy computes, from the raw frame, exactly the network sb3 trained:

=========  =============================================================  ===================
model      tensors                                                        action
=========  =============================================================  ===================
DQN        ``q_net.features_extractor.cnn.{0,2,4}``, ``...linear.0``,      ``argmax Q``
           ``q_net.q_net.0``
PPO        ``features_extractor.cnn.{0,2,4}``, ``...linear.0``,            ``argmax`` of the
           ``action_net`` (empty ``mlp_extractor.policy_net``)             logits
=========  =============================================================  ===================

Nothing is unpickled: the archive is read by :func:`~sarob_audit.integrations.sb3.read_archive`.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
import torch

from sarob_audit.core.image import ImageGrid
from sarob_audit.core.policy import AbstractPolicy, ActionSpec, build_network, cnn_arch
from sarob_audit.errors import CheckpointError, ConfigError

#: sb3 observations are the layer's features times this (exact: a power of two).
FEATURE_SCALE = 1 / 256


class ImageAbstractionWrapper(gymnasium.ObservationWrapper):
    """Observations ``(C, H, W)`` -> the image layer's ``(2C, H, W)`` features times 1/256."""

    def __init__(self, env: gymnasium.Env, grid: ImageGrid) -> None:
        super().__init__(env)
        if tuple(env.observation_space.shape) != grid.obs_shape:
            raise ConfigError(
                f"the environment observes {env.observation_space.shape}, the grid {grid.obs_shape}"
            )
        self.grid = grid
        c, h, w = grid.obs_shape
        self.observation_space = gymnasium.spaces.Box(0.0, 1.0, (2 * c, h, w), dtype=np.float32)

    def observation(self, observation):
        feats = self.grid.features(self.grid.cell_index(np.asarray(observation)))[0]
        return (feats * np.float32(FEATURE_SCALE)).astype(np.float32)


def _prefixes(tensors: dict) -> tuple[str, str, str]:
    """(features prefix, head prefix, algorithm) of a CnnPolicy state dict."""
    if "q_net.features_extractor.cnn.0.weight" in tensors:
        return "q_net.features_extractor.", "q_net.q_net.0.", "dqn"
    for feat in ("features_extractor.", "pi_features_extractor."):
        if f"{feat}cnn.0.weight" in tensors and "action_net.weight" in tensors:
            if any(k.startswith("mlp_extractor.policy_net.") for k in tensors):
                raise ConfigError("PPO CnnPolicy with a policy net_arch is not supported yet")
            return feat, "action_net.", "ppo"
    raise ConfigError("not a stable-baselines3 NatureCNN DQN or PPO (CnnPolicy) model")


def import_sb3_cnn(
    path: str | Path, env_id: str, grid: ImageGrid, *, command=None
) -> AbstractPolicy:
    """A ``CnnPolicy`` DQN/PPO zip trained on :class:`ImageAbstractionWrapper` observations."""
    from sarob_audit.integrations.sb3 import read_archive

    archive = read_archive(path)
    t = archive.tensors
    feat, head, algo = _prefixes(t)
    convs, state = [], {}
    for j, i in enumerate((0, 2, 4)):
        w = t.get(f"{feat}cnn.{i}.weight")
        if w is None or w.ndim != 4 or w.shape[2] != w.shape[3]:
            raise CheckpointError(f"{archive.path.name}: {feat}cnn.{i} is not a square Conv2d")
        convs.append((int(w.shape[0]), int(w.shape[2])))
        state[f"{2 * j}.weight"], state[f"{2 * j}.bias"] = w, t[f"{feat}cnn.{i}.bias"]
    c, h, w_ = grid.obs_shape
    if int(t[f"{feat}cnn.0.weight"].shape[1]) != 2 * c:
        raise ConfigError(
            f"{archive.path.name}: its CNN reads {t[f'{feat}cnn.0.weight'].shape[1]} channels, "
            f"the image layer of {c}-channel frames gives {2 * c}"
        )
    strides = (4, 2, 1)  # sb3's NatureCNN
    lin_w, lin_b = t[f"{feat}linear.0.weight"], t[f"{feat}linear.0.bias"]
    out_w, out_b = t[f"{head}weight"], t[f"{head}bias"]
    n_out = int(out_w.shape[0])
    arch = cnn_arch(
        (2 * c, h, w_),
        [(o, k, s) for (o, k), s in zip(convs, strides)],
        (int(lin_w.shape[0]),),
        n_out,
        input_scale=FEATURE_SCALE,
    )
    net = build_network(arch)
    state.update({"7.weight": lin_w, "7.bias": lin_b, "9.weight": out_w, "9.bias": out_b})
    try:
        net.load_state_dict({k: v.to(torch.float32) for k, v in state.items()}, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"{archive.path.name}: {str(exc).splitlines()[0]}") from None
    info = {
        "source": "stable-baselines3",
        "algorithm": algo,
        "policy": "CnnPolicy (NatureCNN)",
        "sha256": archive.sha256,
        "sb3_version": archive.sb3_version,
        "observations": "ImageAbstractionWrapper: layer features x 1/256",
        "command": command,
    }
    action = ActionSpec.discrete(n_out)
    return AbstractPolicy(grid, net.eval(), action, arch=arch, env_id=env_id, info=info).eval()
