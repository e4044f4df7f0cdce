"""scripts/bundled_results.py measures only the pairs whose certificates are exact everywhere."""

from sarob_audit.models import bundled_models


def test_only_pairs_on_grids_that_sweep_are_measured(bundled_results):
    models = bundled_models()
    pairs = bundled_results.pairs_of(models)
    assert {"mountaincar-dqn", "freeway-dqn", "hopper-ddpg"} <= set(pairs)
    sweeps = {p: bundled_results.sweeps(models[f"{p}-nominal"]) for p in pairs}
    assert sweeps["mountaincar-dqn"] and sweeps["invertedpendulum-ddpg"]
    assert not sweeps["freeway-dqn"]  # an image layer
    assert not sweeps["hopper-ddpg"]  # 16^11 cells
