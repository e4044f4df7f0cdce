"""``scripts/rerecord_evaluation.py``: a checkpoint's evaluation is measured again and recorded,
and nothing else in the file changes."""

from sarob_audit import AbstractPolicy, Grid, load, save
from sarob_audit.core.checkpoint import load_meta, policy_sha256
from sarob_audit.core.policy import ActionSpec
from sarob_audit.train.provenance import evaluate


def test_rerecord_replaces_a_stale_evaluation_and_keeps_the_tensors(
    tmp_path, capsys, rerecord_evaluation
):
    grid = Grid([-1.0, -1.0], [1.0, 1.0], 0.25)
    action = ActionSpec.continuous([-1.0], [1.0], 0.05)
    policy = AbstractPolicy.mlp(grid, (8,), action=action, env_id="sarob_audit/B1-v0", seed=0)
    fresh = evaluate(policy, "sarob_audit/B1-v0", episodes=2, seed=3)
    policy.info = {"command": "by hand", "evaluation": {**fresh, "mean_return": 12345.0}}
    path = tmp_path / "m.pt"
    save(policy, path)
    before = policy_sha256(load(path))

    rerecord_evaluation.rerecord(str(path))

    meta, _ = load_meta(path)
    assert meta["info"]["evaluation"] == fresh  # the same episodes and seed, measured again
    assert meta["info"]["command"] == "by hand"
    assert policy_sha256(load(path)) == before
    assert f"mean_return 12345.0 -> {fresh['mean_return']}" in capsys.readouterr().out
