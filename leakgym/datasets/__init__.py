"""Window datasets for learned leak detection: generation from the batched simulator, storage, loading.

``generate_dataset(config, out_dir, seed)`` (or ``python train.py dataset``) writes a directory
of memory-mappable ``.npy`` arrays plus ``manifest.json``; ``load_dataset(path)`` opens it.
See :mod:`.generate` for what a trace is, :mod:`.profiles` for the speed profiles a trace is
driven with, and :mod:`.storage` for the on-disk layout.
"""

from .config import KIND_NAMES, NEGATIVE_KINDS, DatasetConfig, SamplingParams, SplitSpec, dataset_config
from .generate import FIELDS, generate_dataset, simulate_batch
from .profiles import PROFILE_NAMES, SpeedProfileParams
from .storage import DatasetError, TraceDataset, TraceSplit, load_dataset, read_manifest, verify_dataset

__all__ = [
    "FIELDS",
    "KIND_NAMES",
    "NEGATIVE_KINDS",
    "PROFILE_NAMES",
    "DatasetConfig",
    "DatasetError",
    "SamplingParams",
    "SpeedProfileParams",
    "SplitSpec",
    "TraceDataset",
    "TraceSplit",
    "dataset_config",
    "generate_dataset",
    "load_dataset",
    "read_manifest",
    "simulate_batch",
    "verify_dataset",
]
