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

A model trained on the **raw** frames (its first convolution reads the frame's ``C`` channels,
not the layer's ``2C``) becomes a :class:`~sarob_audit.core.policy.PlainPolicy` on
``(C, H, W)`` frames in ``[0, 255]`` (no layer): the same ``cnn`` architecture with
``input_scale = 1``. sb3 divides such observations by 255 before the CNN
(``normalize_images=True``, its default, read from the readable ``policy_kwargs``); 1/255 is not a
power of two, so the division is folded into the first convolution's weights (``W / 255`` in
float64, then float32), which changes the outputs by float32 rounding only (the tests compare with
sb3 within 1e-5). The imported network is the one that is certified and attacked.

Nothing is unpickled: the archive is read by :func:`~sarob_audit.integrations.sb3.read_archive`.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
import torch

from sarob_audit.core.image import ImageGrid
from sarob_audit.core.observation import ObservationBox
from sarob_audit.core.policy import (
    AbstractPolicy,
    ActionSpec,
    PlainPolicy,
    build_network,
    cnn_arch,
)
from sarob_audit.errors import CheckpointError, ConfigError

#: sb3 observations are the layer's features times this (exact: a power of two).
FEATURE_SCALE = 1 / 256

#: What sb3's ``normalize_images`` divides raw frames by.
PIXEL_SCALE = 255.0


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


def _normalizes_images(archive) -> tuple[bool, str]:
    """Whether sb3 divided the frames by 255 (``normalize_images``), and where that was read."""
    from sarob_audit.integrations.sb3 import _policy_kwargs

    kwargs, pickled = _policy_kwargs(archive)
    value = kwargs.get("normalize_images")
    if isinstance(value, bool):
        return value, f"policy_kwargs['normalize_images'] = {value}"
    if pickled and not kwargs:
        return True, "assumed True (sb3's default): policy_kwargs is stored pickled"
    return True, "sb3's default (policy_kwargs sets no normalize_images)"


def import_sb3_cnn(
    path: str | Path, env_id: str, grid: ImageGrid, *, command=None
) -> AbstractPolicy | PlainPolicy:
    """A ``CnnPolicy`` DQN/PPO zip: an :class:`AbstractPolicy` on ``grid`` if it was trained on
    :class:`ImageAbstractionWrapper` observations (its CNN reads ``2C`` channels), a
    :class:`PlainPolicy` on raw ``grid.obs_shape`` frames if it reads ``C`` (``grid`` then gives
    only the frame shape)."""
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
    reads = int(t[f"{feat}cnn.0.weight"].shape[1])
    if reads not in (c, 2 * c):
        raise ConfigError(
            f"{archive.path.name}: its CNN reads {reads} channels; {c}-channel frames give {c} "
            f"(raw frames, a plain policy) or {2 * c} (the image layer's bounds)"
        )
    plain = reads == c
    info = {
        "source": "stable-baselines3",
        "algorithm": algo,
        "policy": "CnnPolicy (NatureCNN)",
        "sha256": archive.sha256,
        "sb3_version": archive.sb3_version,
        "observations": "ImageAbstractionWrapper: layer features x 1/256",
        "command": command,
    }
    scale = FEATURE_SCALE
    if plain:
        divides, source = _normalizes_images(archive)
        scale = 1.0
        if divides:  # fold sb3's x / 255 into the first convolution
            w0 = state["0.weight"].to(torch.float64) / PIXEL_SCALE
            state["0.weight"] = w0.to(torch.float32)
        info["observations"] = (
            f"raw frames, {'divided by 255 (folded into the first convolution)' if divides else 'not rescaled'}"
            f": {source}"
        )
    strides = (4, 2, 1)  # sb3's NatureCNN
    lin_w, lin_b = t[f"{feat}linear.0.weight"], t[f"{feat}linear.0.bias"]
    out_w, out_b = t[f"{head}weight"], t[f"{head}bias"]
    n_out = int(out_w.shape[0])
    arch = cnn_arch(
        (reads, h, w_),
        [(o, k, s) for (o, k), s in zip(convs, strides)],
        (int(lin_w.shape[0]),),
        n_out,
        input_scale=scale,
    )
    net = build_network(arch)
    state.update({"7.weight": lin_w, "7.bias": lin_b, "9.weight": out_w, "9.bias": out_b})
    try:
        net.load_state_dict({k: v.to(torch.float32) for k, v in state.items()}, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"{archive.path.name}: {str(exc).splitlines()[0]}") from None
    action = ActionSpec.discrete(n_out)
    if plain:
        frames = ObservationBox.frames((c, h, w_), 0.0, 255.0)
        return PlainPolicy(frames, net.eval(), action, arch=arch, env_id=env_id, info=info).eval()
    return AbstractPolicy(grid, net.eval(), action, arch=arch, env_id=env_id, info=info).eval()
