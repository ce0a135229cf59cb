"""``train.py dataset --workers K``: sharded generation is byte-identical to one process, on
the local pool and on Ray, and survives a worker killed mid-shard."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from leakgym.datasets.generate import generate_dataset
from leakgym.datasets.storage import verify_dataset
from leakgym.datasets.generate import simulate_task
from leakgym_agents.distributed import Backend, batch_mapper, ray_available

ROOT = Path(__file__).resolve().parent.parent
TINY = ROOT / "configs" / "dataset" / "tiny.yaml"
OVERRIDES = {"batch_size": 64}
BACKENDS = ["local"] + (["ray"] if ray_available() else [])


def _config():
    from leakgym.datasets.config import dataset_config

    return dataset_config(TINY, **OVERRIDES)


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("one_process") / "data"
    generate_dataset(_config(), out, seed=3, progress=False)
    return _files(out)


def simulate_or_die(*task):
    """simulate_task, but the worker of batch 1 of the first split dies the first time."""
    marker = Path(os.environ["LEAKGYM_TEST_MARKER"])
    if task[-1] == 1 and not marker.exists():
        marker.write_text("died")
        os._exit(1)
    return simulate_task(*task)


@pytest.mark.parametrize("kind", BACKENDS)
def test_sharded_generation_is_byte_identical(kind, reference, tmp_path):
    mapper = batch_mapper(Backend(kind=kind, workers=2))
    try:
        generate_dataset(_config(), tmp_path / "data", seed=3, progress=False, map_batches=mapper)
    finally:
        mapper.close()
    assert _files(tmp_path / "data") == reference


@pytest.mark.slow
@pytest.mark.parametrize("kind", BACKENDS)
def test_a_worker_killed_mid_shard_is_retried_and_the_dataset_verifies(kind, reference, tmp_path, monkeypatch):
    monkeypatch.setenv("LEAKGYM_TEST_MARKER", str(tmp_path / "marker"))
    if kind == "ray":
        from ray import cloudpickle

        cloudpickle.register_pickle_by_value(sys.modules[__name__])
        import ray

        ray.shutdown()  # a fresh instance that sees the marker variable
    mapper = batch_mapper(Backend(kind=kind, workers=2, max_retries=2))
    inner = mapper

    def dying_mapper(function, tasks):
        return inner(simulate_or_die, tasks)

    try:
        generate_dataset(_config(), tmp_path / "data", seed=3, progress=False, map_batches=dying_mapper)
    finally:
        mapper.close()
    assert (tmp_path / "marker").is_file()
    verify_dataset(tmp_path / "data")
    assert _files(tmp_path / "data") == reference


@pytest.fixture(autouse=True, scope="module")
def _stop_ray_after_module():
    """Leave no Ray instance running for the tests after this module."""
    yield
    if ray_available():
        import ray

        ray.shutdown()
