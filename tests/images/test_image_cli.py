"""End to end on a tiny CNN: save, load, certify, attack and report, and the one-line errors."""

import json

import numpy as np
import pytest
from checks import one_line_error
from typer.testing import CliRunner

from sarob_audit.cli.app import app
from sarob_audit.core import checkpoint
from sarob_audit.core.image import ImageGrid
from sarob_audit.core.policy import AbstractPolicy, tiny_cnn_arch
from sarob_audit.envs.atari import PIXELS_ID

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    grid = ImageGrid((2, 12, 12), 0, 256, 8)
    policy = AbstractPolicy.cnn(
        grid, 3, arch=tiny_cnn_arch(grid.obs_shape, 3), seed=1, env_id=PIXELS_ID
    )
    return checkpoint.save(policy, tmp_path_factory.mktemp("m") / "tiny.pt")


def test_certify_attack_report_end_to_end(model, tmp_path):
    res = run("certify", model, "--episodes", 1, "--max-frames", 4, "--json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["summary"]["frames"] == 4
    assert [b["eps_pixels"] for b in doc["summary"]["budgets"]] == [1.0, 3.0, 5.0]
    for f in doc["frames"]:
        assert f["upper"] is None or f["lower"] <= f["upper"]

    res = run("report", model, "--episodes", 1, "--max-frames", 4, "--out", tmp_path / "r")
    assert res.exit_code == 0, res.output
    html = (tmp_path / "r" / "index.html").read_text()
    assert html.count("data:image/png;base64,") == 3
    assert len(html) < 3_000_000
    assert "http://" not in html and "https://" not in html
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    assert {a["attack"] for a in results["attacks"]} == {"pgd", "gaussian", "uniform"}
    assert results["consistency_violations"] == 0
    assert results["episodes"][0]["attack"] == "clean"
    assert "## Certificates per budget" in (tmp_path / "r" / "report.md").read_text()


def test_bad_input_gets_one_line(model, tmp_path):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((3, 1, 12, 12)))
    one_line_error(run("certify", model, "--states", bad), "expected (B, 2, 12, 12)")
    one_line_error(run("certify", model, "--strategy", "global"), "--strategy", "vector")
    one_line_error(run("report", model, "--dims", "0,1"), "--dims", "vector")
    one_line_error(run("report", model, "--fail-under", "certified@0.01>=0.9"), "--fail-under")


def test_vector_model_refuses_pixels(tmp_path):
    from sarob_audit.core.grid import Grid

    vec = AbstractPolicy.mlp(Grid([0, 0], [1, 1], 0.25), hidden=(4,), n_actions=2, seed=0)
    path = checkpoint.save(vec, tmp_path / "v.pt")
    one_line_error(run("certify", path, "--pixels", "1"), "--pixels")


def test_unknown_atari_id_names_the_extra():
    from sarob_audit.envs.atari import make_image_env
    from sarob_audit.errors import ConfigError

    with pytest.raises(ConfigError, match=r"\.\[atari\]"):
        make_image_env("ALE/NoSuchGame-v5")


def test_bad_granularity_and_unknown_ale_id_from_the_command_line(tmp_path):
    zip_path = tmp_path / "m.zip"
    zip_path.write_bytes(b"")
    out = ["--out", tmp_path / "o.pt"]
    one_line_error(
        run("import", "sb3", zip_path, "--env", PIXELS_ID, "--granularity", 7, *out),
        "granularity 7",
        "does not divide",
    )
    one_line_error(
        run("import", "sb3", zip_path, "--env", "ALE/NoSuchGame-v5", *out),
        "ALE/NoSuchGame-v5",
        '.[atari]"',
    )
    one_line_error(run("train", "--env", "ALE/NoSuchGame-v5", "--steps", 10, *out), '.[atari]"')
    assert not (tmp_path / "o.pt").exists()


def test_inspect_shows_the_image_grid_and_attack_points_to_report(model):
    res = run("inspect", model)
    assert res.exit_code == 0, res.output
    assert "2x12x12 frames, 32/32 cells per pixel" in res.output
    card = json.loads(run("inspect", model, "--json").output)
    assert card["grid"]["cells_per_pixel"] == [32, 32] and card["grid"]["obs_shape"] == [2, 12, 12]
    res = run("attack", model, "--pgd", "eps=3", "--episodes", 1)
    one_line_error(res, "sarob-audit report MODEL --episodes N")
