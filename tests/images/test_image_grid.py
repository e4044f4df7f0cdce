"""The image layer is the vector rule per pixel: indices, features, bad input, checkpoints."""

import numpy as np
import pytest
import torch

from sarob_audit.core import checkpoint
from sarob_audit.core.grid import Grid
from sarob_audit.core.image import ImageGrid
from sarob_audit.errors import CheckpointError, GridError, StateError


def _nasty_values(grid: ImageGrid, rng) -> np.ndarray:
    """Frames of edges, their float64 neighbours, out-of-bounds values and random floats."""
    c, h, w = grid.frame
    pool = []
    for e in grid.channel_edges:
        pool += [e, np.nextafter(e, -np.inf), np.nextafter(e, np.inf)]
    pool += [np.array([-1e9, -0.5, 255.0, 256.0, 300.0, 1e9])]
    pool = np.concatenate(pool)
    x = rng.choice(pool, size=(4, c, h, w))
    x[1] = rng.uniform(-10, 266, (c, h, w))
    return x


def test_index_is_the_vector_rule_per_pixel():
    grid = ImageGrid((2, 3, 4), [0.0, -1.0], [256.0, 1.0], [8.0, 0.25])
    rng = np.random.default_rng(0)
    x = _nasty_values(grid, rng)
    c, h, w = grid.frame
    low = np.repeat(grid.low, h * w)
    high = np.repeat(grid.high, h * w)
    gran = np.repeat(grid.granularity, h * w)
    vector = Grid(low, high, gran)
    flat = x.reshape(len(x), -1)
    assert (grid.cell_index(x).reshape(len(x), -1) == vector.cell_index(flat)).all()
    feats = grid.features(grid.cell_index(x)).reshape(len(x), -1)
    assert (feats == vector.features(vector.cell_index(flat))).all()


def test_layer_matches_the_grid_on_every_float():
    from sarob_audit.core.layer import AbstractionLayer

    grid = ImageGrid((3, 5, 5), 0, 256, 8)
    x = _nasty_values(grid, np.random.default_rng(1))
    layer = AbstractionLayer(grid)
    idx = layer.cell_index(torch.as_tensor(x)).numpy()
    assert (idx == grid.cell_index(x)).all()
    out = layer(torch.as_tensor(x)).numpy()
    assert out.shape == (4, 6, 5, 5)
    lo, hi = grid.cell_box(idx)
    assert (out[:, :3] == lo).all() and (out[:, 3:] == hi).all()
    # an edge value belongs to the cell above it; one ulp below it to the cell below
    assert grid.cell_index(np.full((3, 5, 5), 8.0))[0, 0, 0, 0] == 1
    assert grid.cell_index(np.full((3, 5, 5), np.nextafter(8.0, 0)))[0, 0, 0, 0] == 0


def test_straight_through_passes_the_identity():
    from sarob_audit.core.layer import AbstractionLayer

    grid = ImageGrid((1, 2, 2), 0, 256, 8)
    x = torch.tensor([[[[3.0, 9.0], [250.0, 17.0]]]], requires_grad=True)
    out = AbstractionLayer(grid)(x, straight_through=True)
    assert (out.detach().numpy() == grid.features(grid.cell_index(x.detach().numpy()))).all()
    out.sum().backward()
    assert (x.grad == 2).all()


def test_bad_frames_and_grids_get_one_line_errors():
    grid = ImageGrid((4, 84, 84), 0, 256, 8)
    with pytest.raises(StateError, match=r"expected \(B, 4, 84, 84\)") as exc:
        grid.check_states(np.zeros((2, 84, 84)))
    assert "\n" not in str(exc.value)
    with pytest.raises(StateError, match="non-finite"):
        grid.check_states(np.full((4, 84, 84), np.nan))
    with pytest.raises(GridError, match="does not divide"):
        ImageGrid((4, 84, 84), 0, 256, 7)
    with pytest.raises(GridError, match="needs a vector grid"):
        _ = grid.n_cells
    with pytest.raises(GridError, match="needs a vector grid"):
        _ = grid.edges


def test_per_channel_edges_not_per_pixel():
    grid = ImageGrid((4, 84, 84), 0, 256, 8)
    assert [len(e) for e in grid.channel_edges] == [33] * 4
    assert grid.n == 4 * 84 * 84 and grid.obs_shape == (4, 84, 84)


def test_cnn_checkpoint_round_trip(tmp_path, tiny_policy, frames):
    path = checkpoint.save(tiny_policy, tmp_path / "cnn.pt")
    back = checkpoint.load(path)
    assert back.grid == tiny_policy.grid and back.grid.is_image
    assert (back.q_values(frames) == tiny_policy.q_values(frames)).all()


def test_cnn_checkpoint_that_does_not_fit_the_grid(tmp_path, tiny_policy):
    from sarob_audit.core.policy import AbstractPolicy, tiny_cnn_arch

    wrong = AbstractPolicy.cnn(
        ImageGrid((1, 12, 12)), 3, arch=tiny_cnn_arch((1, 12, 12), 3), seed=0
    )
    wrong.grid = tiny_policy.grid  # a CNN for 1 channel saved with a 2-channel grid
    path = checkpoint.save(wrong, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="the CNN takes"):
        checkpoint.load(path)


def test_nature_cnn_shapes():
    from sarob_audit.core.policy import AbstractPolicy

    policy = AbstractPolicy.cnn(ImageGrid((4, 84, 84)), 3, seed=0)
    convs = [m for m in policy.net if isinstance(m, torch.nn.Conv2d)]
    assert [(m.out_channels, m.kernel_size[0], m.stride[0]) for m in convs] == [
        (32, 8, 4),
        (64, 4, 2),
        (64, 3, 1),
    ]
    assert policy.q_values(np.zeros((4, 84, 84))).shape == (1, 3)


@pytest.mark.parametrize(
    "low, high, g",
    [(0.0, 256.0, 8.0), (10.0, 200.0, [5.0, 19.0]), ([0.0, 6.0], 256.0, [8.0, 12.5])],
)
def test_byte_lookup_equals_the_searched_cells_and_features(low, high, g):
    """Every byte value, on grids whose edges fall between bytes and whose bounds cut the byte
    range (values outside go to the edge cells), gets the searched index and features."""
    grid = ImageGrid((2, 16, 16), low, high, g)
    frames = np.arange(2 * 2 * 16 * 16).reshape(2, 2, 16, 16).astype(np.uint8)  # every byte
    ref = grid.cell_index(frames.astype(np.float64))
    assert np.array_equal(grid.byte_index(frames), ref)
    assert np.array_equal(grid.byte_features(frames), grid.features(ref))
    with pytest.raises(StateError, match="uint8"):
        grid.byte_features(frames.astype(np.float64))


def test_policy_acts_on_byte_frames_as_on_their_float_values(tiny_policy):
    frames = np.random.default_rng(4).integers(0, 256, (9, 2, 12, 12)).astype(np.uint8)
    assert np.array_equal(tiny_policy.act(frames), tiny_policy.act(frames.astype(np.float64)))
    np.testing.assert_array_equal(
        tiny_policy.q_values(frames), tiny_policy.q_values(frames.astype(np.float64))
    )
