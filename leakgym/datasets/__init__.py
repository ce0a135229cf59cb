"""Window datasets for learned leak detection: generation from the batched simulator, storage, loading.

``generate_dataset(config, out_dir, seed)`` (or ``python train.py dataset``) writes a directory
of memory-mappable ``.npy`` arrays plus ``manifest.json``; ``load_dataset(path)`` opens it.
See :mod:`.generate` for what a trace is and :mod:`.storage` for the on-disk layout.
"""

from .config import (KIND_NAMES, NEGATIVE_KINDS, DatasetConfig, SamplingParams, SplitSpec, dataset_config)
from .generate import FIELDS, generate_dataset, simulate_batch
from .storage import DatasetError, TraceDataset, TraceSplit, load_dataset, read_manifest, verify_dataset

__all__ = ["FIELDS", "KIND_NAMES", "NEGATIVE_KINDS", "DatasetConfig", "DatasetError", "SamplingParams", "SplitSpec",
           "TraceDataset", "TraceSplit", "dataset_config", "generate_dataset", "load_dataset", "read_manifest",
           "simulate_batch", "verify_dataset"]
