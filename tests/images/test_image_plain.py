"""Plain image policies (a CNN on raw frames, no layer): checkpoints, sound certified intervals in
pixel units, and the command line from certify to report."""

import json

import numpy as np
import pytest
import torch
from checks import one_line_error
from typer.testing import CliRunner

from sarob_audit.bounds import Relaxation
from sarob_audit.certify.image import certify_frames
from sarob_audit.cli.app import app
from sarob_audit.core import checkpoint
from sarob_audit.core.observation import ObservationBox
from sarob_audit.core.policy import ActionSpec, PlainPolicy, build_network, cnn_arch
from sarob_audit.envs.atari import PIXELS_ID
from sarob_audit.errors import StateError

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def plain_policy():
    """A random tiny CNN on raw 2x12x12 frames in [0, 255] (the tiny game's)."""
    torch.manual_seed(3)
    arch = cnn_arch((2, 12, 12), ((4, 3, 2), (8, 3, 1)), (16,), 3, input_scale=1.0)
    net = build_network(arch)
    with torch.no_grad():
        net[0].weight.mul_(1 / 64)  # raw pixels: keep the activations of order one
    frames = ObservationBox.frames((2, 12, 12), 0, 255)
    return PlainPolicy(frames, net.eval(), ActionSpec.discrete(3), arch=arch, env_id=PIXELS_ID)


@pytest.fixture(scope="module")
def plain_model(plain_policy, tmp_path_factory):
    return checkpoint.save(plain_policy, tmp_path_factory.mktemp("plain") / "plain.pt")


def test_checkpoint_round_trip_keeps_the_plain_kind(plain_policy, plain_model):
    loaded = checkpoint.load(plain_model)
    assert loaded.kind == "plain" and loaded.observation.shape == (2, 12, 12)
    assert loaded.observation.describe() == "2x12x12 frames (no grid), pixel values in [0, 255]"
    x = np.random.default_rng(0).integers(0, 256, (5, 2, 12, 12)).astype(np.float64)
    np.testing.assert_array_equal(loaded.q_values(x), plain_policy.q_values(x))
    with pytest.raises(StateError, match=r"expected \(B, 2, 12, 12\)"):
        loaded.act(np.zeros((1, 288)))


@pytest.mark.parametrize("relaxation", list(Relaxation))
def test_plain_interval_is_sound_by_sampling(plain_policy, relaxation):
    rng = np.random.default_rng(1)
    frames = rng.uniform(0, 255, (4, 2, 12, 12))
    certs = certify_frames(plain_policy, frames, relaxation=relaxation)
    assert (certs.lower > 0).all() and (certs.lower <= certs.upper).all()
    assert not certs.exact.any()
    for b, frame in enumerate(frames):
        r = np.nextafter(certs.lower[b], 0)  # strictly inside the certified ball
        signs = rng.choice([-1.0, 1.0], (200, *frame.shape))
        inside = rng.uniform(-r, r, (200, *frame.shape))
        pts = frame + np.concatenate([signs * r, inside])  # corners of the box, then inside it
        assert (plain_policy.act(pts) == certs.actions[b]).all()
        # the witness is a verified change at a distance of at most the upper bound
        assert np.isfinite(certs.upper[b])
        w = certs.witness[b]
        assert np.abs(w - frame).max() <= certs.upper[b]
        assert plain_policy.act(w[None])[0] == certs.witness_action[b] != certs.actions[b]


def test_plain_cli_certify_attack_report(plain_model, tmp_path):
    frames = np.random.default_rng(2).integers(0, 256, (2, 2, 12, 12)).astype(np.float64)
    np.save(tmp_path / "frames.npy", frames)
    res = run("certify", plain_model, "--states", tmp_path / "frames.npy", "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["summary"]["frames"] == 2
    assert all(f["lower"] <= f["upper"] and not f["exact"] for f in doc["frames"])
    res = run("attack", plain_model, "--pgd", "eps=3", "--episodes", 1)
    assert res.exit_code == 0, res.output
    assert "ok (" in res.output  # the consistency check ran and found no violation
    assert "weights unit [1] * 288:" in res.output  # not 288 ones on the threat line
    res = run(
        "report",
        plain_model,
        "--states",
        tmp_path / "frames.npy",
        "--no-attacks",
        "--out",
        tmp_path / "r",
    )
    assert res.exit_code == 0, res.output
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    assert results["consistency_violations"] == 0


def test_plain_cli_bad_input(plain_model, tmp_path):
    np.save(tmp_path / "bad.npy", np.zeros((2, 1, 12, 12)))
    one_line_error(run("certify", plain_model, "--states", tmp_path / "bad.npy"), "(B, 2, 12, 12)")
    one_line_error(run("certify", plain_model, "--strategy", "global"), "--strategy", "vector")
    one_line_error(run("report", plain_model, "--dims", "0,1"), "--dims", "vector")
    one_line_error(run("attack", plain_model, "--cell", "eps=3"), "--cell")
