"""sb3 CnnPolicy DQN and PPO trained on ImageAbstractionWrapper observations import exactly."""

import gymnasium
import numpy as np
import pytest
import torch

from sarob_audit.core.image import ImageGrid
from sarob_audit.integrations.sb3_images import ImageAbstractionWrapper, import_sb3_cnn

sb3 = pytest.importorskip("stable_baselines3")


class Frames(gymnasium.Env):
    """Random 1x36x36 frames (36x36: the smallest input sb3's NatureCNN accepts)."""

    observation_space = gymnasium.spaces.Box(0, 255, (1, 36, 36), dtype=np.uint8)
    action_space = gymnasium.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.np_random.integers(0, 256, (1, 36, 36), dtype=np.uint8), {}

    def step(self, action):
        return self.np_random.integers(0, 256, (1, 36, 36), dtype=np.uint8), 0.0, False, False, {}


@pytest.mark.parametrize("algo", ["DQN", "PPO"])
def test_cnn_policy_imports_to_the_same_network(algo, tmp_path, monkeypatch):
    before = torch.get_num_threads()
    torch.set_num_threads(1)  # a small CNN: the thread pool costs more than it saves
    try:
        _check(algo, tmp_path)
    finally:
        torch.set_num_threads(before)


def _check(algo, tmp_path):
    grid = ImageGrid((1, 36, 36))
    env = ImageAbstractionWrapper(Frames(), grid)
    cls = getattr(sb3, algo)
    kw = (
        dict(buffer_size=100, learning_starts=10**9)
        if algo == "DQN"
        else dict(n_steps=16, batch_size=16)
    )
    model = cls("CnnPolicy", env, policy_kwargs=dict(normalize_images=False), seed=0, **kw)
    model.save(tmp_path / "m.zip")
    policy = import_sb3_cnn(tmp_path / "m.zip", "test", grid)
    x = np.random.default_rng(0).uniform(-5, 260, (16, 1, 36, 36))
    obs = np.stack([env.observation(o) for o in x])
    with torch.no_grad():
        if algo == "DQN":
            ref = model.q_net(torch.as_tensor(obs)).numpy()
        else:
            dist = model.policy.get_distribution(torch.as_tensor(obs))
            ref = dist.distribution.logits.numpy()
    ours = policy.q_values(x)
    if algo == "PPO":  # sb3 keeps log-softmax logits: the same up to a per-row constant
        ours = ours - torch.logsumexp(torch.as_tensor(ours), 1, keepdim=True).numpy()
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-5)
    assert (policy.act(x) == model.predict(obs, deterministic=True)[0]).all()


@pytest.mark.parametrize("algo, normalize", [("DQN", True), ("PPO", False)])
def test_raw_frame_cnn_policy_imports_as_a_plain_policy(algo, normalize, tmp_path):
    from typer.testing import CliRunner

    from sarob_audit.cli.app import app
    from sarob_audit.core import checkpoint

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cls = getattr(sb3, algo)
        kw = (
            dict(buffer_size=100, learning_starts=10**9)
            if algo == "DQN"
            else dict(n_steps=16, batch_size=16)
        )
        kwargs = dict(normalize_images=normalize)
        model = cls("CnnPolicy", Frames(), policy_kwargs=kwargs, seed=0, **kw)
        model.save(tmp_path / "raw.zip")
        policy = import_sb3_cnn(tmp_path / "raw.zip", "test", ImageGrid((1, 36, 36)))
        assert policy.kind == "plain" and policy.observation.shape == (1, 36, 36)
        x = np.random.default_rng(0).integers(0, 256, (16, 1, 36, 36)).astype(np.float64)
        obs = torch.as_tensor(x, dtype=torch.float32)
        with torch.no_grad():
            if algo == "DQN":  # sb3 divides uint8-range frames by 255 when normalize_images
                ref = model.q_net(obs).numpy()
            else:
                ref = model.policy.get_distribution(obs).distribution.logits.numpy()
        ours = policy.q_values(x)
        if algo == "PPO":
            ours = ours - torch.logsumexp(torch.as_tensor(ours), 1, keepdim=True).numpy()
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-5)
        assert (policy.act(x) == model.predict(x.astype(np.uint8), deterministic=True)[0]).all()
    finally:
        torch.set_num_threads(before)
    runner = CliRunner()
    res = runner.invoke(
        app,
        ["import", "sb3", str(tmp_path / "raw.zip"), "--env", "sarob_audit/Pixels-v0"]
        + ["--out", str(tmp_path / "p.pt")],
    )
    # the tiny game observes 2x12x12 frames, this model 1x36x36: refused in one line
    assert res.exit_code != 0 and res.output.strip().startswith("error:"), res.output
    assert len(res.output.strip().splitlines()) == 1
    if algo == "DQN":
        saved = checkpoint.save(policy, tmp_path / "raw.pt")
        assert checkpoint.load(saved).kind == "plain"
