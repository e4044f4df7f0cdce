"""The Ray backend returns what the local one does: same results, same order, same errors.

Every test shares one local Ray instance with 2 CPUs (``ray_instance`` in tests/conftest.py).
The unit functions live in this module; Ray's pickler is told to send them by value, since
workers cannot import a test module by name.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="the ray extra is not installed")

from sarob_audit.backends import Backend, BackendError, LocalExecutor, executor_for  # noqa: E402
from sarob_audit.backends.ray import RayExecutor  # noqa: E402
from sarob_audit.errors import StateError  # noqa: E402


@pytest.fixture(scope="module")
def executor(ray_instance):
    ray_instance.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    with RayExecutor() as ex:
        yield ex


@dataclass(frozen=True)
class Seeded:
    """A unit that carries its own seed."""

    seed: int
    n: int


def matrix_unit(shared: np.ndarray, k: int) -> np.ndarray:
    return np.linalg.matrix_power(shared + k, 3) @ np.arange(len(shared), dtype=float)


def seeded_unit(scale: float, unit: Seeded) -> np.ndarray:
    return scale * np.random.default_rng(unit.seed).normal(size=unit.n)


def sleepy_unit(shared, unit: tuple[int, float]) -> int:
    time.sleep(unit[1])
    return unit[0] * 10


def failing_unit(shared, k: int) -> int:
    if k == 3:
        raise StateError(f"state {k} has NaN at dimension 1")
    return k


def buggy_unit(shared, k: int) -> int:
    return {}[k]


def crashing_unit(marker_dir: str, k: int) -> int:
    """Unit 2 kills its worker process on its first attempt (a marker file remembers it)."""
    marker = Path(marker_dir) / f"attempt-{k}"
    if k == 2 and not marker.exists():
        marker.write_text(str(os.getpid()))
        os._exit(1)
    return k * k


def always_crashing_unit(shared, k: int) -> int:
    os._exit(1)


def gated_unit(release: str, k: int) -> int:
    """Unit 1 waits until the progress bar has seen unit 0 finish (it writes ``release``)."""
    if k == 1:
        deadline = time.monotonic() + 30
        while not Path(release).exists():
            if time.monotonic() > deadline:
                raise TimeoutError("the bar was not advanced while tasks ran")
            time.sleep(0.02)
    return k


def threads_unit(shared, k: int) -> int:
    import torch

    return torch.get_num_threads()


def where_unit(shared, k: int) -> tuple[int, int]:
    time.sleep(0.02)
    return os.getpid(), id(shared)


def policy_unit(policy, states: np.ndarray) -> np.ndarray:
    return policy.act(states)


class RecordingBar:
    def __init__(self, on_advance=None) -> None:
        self.amounts: list[int] = []
        self._on_advance = on_advance

    def advance(self, amount: int = 1) -> None:
        self.amounts.append(amount)
        if self._on_advance is not None:
            self._on_advance()


def test_deterministic_function_equals_local(executor):
    shared = np.random.default_rng(0).normal(size=(6, 6))
    units = list(range(7))
    got = executor.map(matrix_unit, units, shared=shared)
    want = LocalExecutor().map(matrix_unit, units, shared=shared)
    assert len(got) == len(want) == 7
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)


def test_seeded_function_equals_local(executor):
    units = [Seeded(seed=s, n=100) for s in (5, 1, 9, 1, 0)]
    got = executor.map(seeded_unit, units, shared=2.0)
    want = LocalExecutor().map(seeded_unit, units, shared=2.0)
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)
    np.testing.assert_array_equal(got[1], got[3])  # the same seed, on whatever worker


def test_order_kept_when_later_units_finish_first(executor):
    units = [(i, 0.3 - 0.05 * i) for i in range(6)]
    assert executor.map(sleepy_unit, units) == [0, 10, 20, 30, 40, 50]


def test_bar_advances_by_size_as_tasks_complete(executor, tmp_path):
    release = tmp_path / "release"
    bar = RecordingBar(on_advance=lambda: release.touch())
    assert executor.map(gated_unit, [0, 1], shared=str(release), bar=bar, sizes=[7, 5]) == [0, 1]
    assert bar.amounts == [7, 5]  # unit 1 finished only after the bar saw unit 0


def test_shared_is_put_once_per_object(executor, monkeypatch):
    puts = []
    real_put = ray.put

    def counting_put(value, **kw):
        puts.append(value)
        return real_put(value, **kw)

    monkeypatch.setattr(ray, "put", counting_put)
    shared = np.arange(36.0).reshape(6, 6)
    first = executor.map(matrix_unit, list(range(5)), shared=shared)
    again = executor.map(matrix_unit, list(range(5)), shared=shared)
    assert len(puts) == 1 and puts[0] is shared
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    executor.map(matrix_unit, [0], shared=shared.copy())  # another object: put again
    assert len(puts) == 2


def test_each_worker_deserializes_shared_once(executor):
    seen: dict[int, set[int]] = {}
    for pid, obj in executor.map(where_unit, list(range(12)), shared=np.arange(5.0)):
        seen.setdefault(pid, set()).add(obj)
    assert all(len(objects) == 1 for objects in seen.values())


def test_policy_travels_through_the_object_store(executor):
    from fakes import random_policy

    policy = random_policy(3, seed=4, n_actions=4)
    rng = np.random.default_rng(1)
    blocks = [
        rng.uniform(np.array(policy.grid.low) - 1, np.array(policy.grid.high) + 1, size=(50, 3))
        for _ in "abc"
    ]
    got = executor.map(policy_unit, blocks, shared=policy)
    want = LocalExecutor().map(policy_unit, blocks, shared=policy)
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)


def test_image_episodes_on_ray_equal_local(executor):
    from sarob_audit.audit.images import ImageAuditConfig, episode_rows
    from sarob_audit.core.image import ImageGrid
    from sarob_audit.core.policy import AbstractPolicy, tiny_cnn_arch

    grid = ImageGrid((2, 12, 12), 0, 256, 8)
    policy = AbstractPolicy.cnn(grid, 3, arch=tiny_cnn_arch(grid.obs_shape, 3), seed=1)
    config = ImageAuditConfig(budgets=(3.0, 40.0), episodes=2, max_steps=20, seed=2)
    fields = ("attack", "eps_pixels", "mean_return", "std_return", "steps", "action_change_rate")
    got, want = (
        [[getattr(r, f) for f in fields] for r in rows]
        for rows in (
            episode_rows(policy, config, "sarob_audit/Pixels-v0", executor=executor),
            episode_rows(policy, config, "sarob_audit/Pixels-v0"),
        )
    )
    assert got == want


def test_sarob_error_in_a_task_is_raised_as_itself(executor):
    with pytest.raises(StateError) as caught:
        executor.map(failing_unit, list(range(6)))
    assert type(caught.value) is StateError
    assert str(caught.value) == "state 3 has NaN at dimension 1"


def test_a_bug_in_a_task_is_raised_as_locally(executor):
    with pytest.raises(KeyError) as caught:
        executor.map(buggy_unit, [4])
    assert type(caught.value) is KeyError and caught.value.args == (4,)


def test_killed_worker_is_retried_and_the_result_unchanged(executor, tmp_path):
    units = list(range(6))
    got = executor.map(crashing_unit, units, shared=str(tmp_path))
    assert (tmp_path / "attempt-2").exists()  # the worker of unit 2 did die once
    assert (
        got
        == LocalExecutor().map(crashing_unit, units, shared=str(tmp_path))
        == [k * k for k in units]
    )


def test_retries_used_up_is_one_backend_error(ray_instance):
    with RayExecutor(max_retries=0) as ex:
        with pytest.raises(BackendError, match=r"^the Ray run failed: ") as caught:
            ex.map(always_crashing_unit, [0])
    assert "\n" not in str(caught.value)


def test_torch_runs_on_the_cpus_of_the_task(ray_instance):
    import torch

    tensor = torch.zeros(3)  # unpickling it imports torch in the worker before the unit runs
    with RayExecutor() as one, RayExecutor(cpus_per_task=2) as two:
        assert one.map(threads_unit, [0, 1], shared=tensor) == [1, 1]
        assert two.map(threads_unit, [0, 1], shared=tensor) == [2, 2]


def test_executor_for_ray_and_an_empty_map(ray_instance):
    with executor_for(Backend.RAY, address=None) as ex:
        assert isinstance(ex, RayExecutor)
        assert ex.map(matrix_unit, [], shared=np.eye(2)) == []
    assert ray_instance.is_initialized()  # the executor did not stop Ray it did not start


def test_unreachable_address_is_one_line(monkeypatch):
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    with pytest.raises(BackendError, match=r"^no Ray cluster answers at 127\.0\.0\.1:9 "):
        RayExecutor(address="127.0.0.1:9")


def test_num_cpus_with_an_address_is_refused():
    with pytest.raises(BackendError, match="num_cpus sets the size of a new local Ray instance"):
        RayExecutor(address="head:6379", num_cpus=2)


def test_ray_address_from_the_environment_is_used(monkeypatch):
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:9")
    with pytest.raises(BackendError, match=r"^no Ray cluster answers at 127\.0\.0\.1:9 "):
        RayExecutor()


def test_an_instance_it_starts_is_stopped_by_close(ray_instance):
    # A new interpreter, so that the executor starts its own local instance (1 CPU).
    code = (
        "import json, operator, ray\n"
        "from sarob_audit.backends.ray import RayExecutor\n"
        "ex = RayExecutor(num_cpus=1)\n"
        "out = ex.map(operator.add, [1, 2, 3], shared=10)\n"
        "up = ray.is_initialized()\n"
        "ex.close()\n"
        "print(json.dumps([out, up, ray.is_initialized()]))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert json.loads(done.stdout.strip().splitlines()[-1]) == [[11, 12, 13], True, False]


def test_workers_and_episodes_per_task(executor):
    assert executor.workers == 2  # the fixture's 2 CPUs, one per task
    assert executor.episodes_per_task is None
    with pytest.raises(BackendError, match="episodes_per_task must be at least 1, got 0"):
        RayExecutor(episodes_per_task=0)


def short_mountain_car():
    from sarob_audit.envs.defaults import make_env

    return make_env("MountainCar-v0", max_episode_steps=30)


def test_attack_rows_on_ray_in_blocks_of_one_equal_local(ray_instance, executor):
    """One episode per task against one lockstep block of 3 per row (the CLI test covers the
    default cut)."""
    from sarob_audit.attacks import attack_document, parse, run_attacks
    from sarob_audit.core.checkpoint import load
    from sarob_audit.models import resolve_model

    policy = load(resolve_model(None))
    specs = [*parse("pgd", "eps=0.05,steps=3"), *parse("gaussian", "sigma=0.05")]

    def document(ex):
        report = run_attacks(policy, specs, episodes=3, seed=4, env=short_mountain_car, executor=ex)
        doc = attack_document(report)
        doc.pop("timing")
        return doc

    with RayExecutor(episodes_per_task=1) as on_ray:
        assert document(on_ray) == document(LocalExecutor())
