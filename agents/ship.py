"""Copy trained models into the package (``leakgym/pretrained/``), stripped, pinned and described.

    python -m leakgym_agents.ship classifier runs/classifier_v4/best.pt --env-id leakgym/PipeInspection-v4 \\
        --config configs/classifier/default.yaml --data configs/dataset/default.yaml --commit COMMIT \\
        --results detector_leaknet
    python -m leakgym_agents.ship policy runs/ppo_v4/leakgym-PipeInspection-v4.zip \\
        --config configs/policy/ppo_leaknet.yaml --commit COMMIT --results policy_leaknet

Each model is read once; the bytes to ship are made and validated in memory, and those same
bytes are written (atomically) and pinned by SHA-256 in ``leakgym/pretrained/manifest.json``
together with the model card's fields (env id, implementation options, data, config, commit,
training time, the names of the result files in ``benchmarks/results/`` that hold its figures).
``python -m benchmarks.report`` renders the cards into ``docs/models.md``. The training time
defaults to what the model's own files recorded (the classifier's ``metrics.elapsed_s``, the
``wall_time_s`` of the policy run's ``run.json``).

* The classifier loses its optimiser, scheduler and generator states (what ``--resume`` needs,
  not inference); the dataset path is reduced to the folder name, so no machine's paths ship.
* The policy zip loses every cloudpickled field that inference does not need (episode state,
  buffers, schedules; ``policy_kwargs`` and ``clip_range`` become plain JSON). The three that
  ``stable_baselines3.PPO.load`` cannot do without (``policy_class``, ``observation_space``,
  ``action_space``) are replaced by pickles of the known SB3 policy class and of Boxes rebuilt
  from the policy's own environment config, so nothing a training run left in them ships. Its
  metadata records the SHA-256 of the detector it runs with (the shipped LeakNet for
  ``detector: pretrained``); a policy that recorded another detector is refused.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from leakgym.io.atomic import atomic_write_bytes
from leakgym.io.errors import CheckpointError
from leakgym.io.jsonfiles import atomic_write_json
from leakgym.shipped import MANIFEST, MANIFEST_FORMAT, PRETRAINED, pretrained_dir
from leakgym.version import __version__

TARGET = pretrained_dir()
# What SB3's load cannot rebuild by itself; every other pickled field is dropped or made JSON.
SB3_REQUIRED = ("policy_class", "observation_space", "action_space")


def _sha256(blob: bytes) -> str:
    import hashlib

    return hashlib.sha256(blob).hexdigest()


def _validated_path(blob: bytes, suffix: str, check) -> Any:
    """Run ``check(path)`` on ``blob`` written to a private temporary file (the readers take a
    path); the bytes checked are the bytes the caller then writes."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"model{suffix}"
        path.write_bytes(blob)
        return check(path)


def _card(card: dict[str, Any] | None, **recorded: Any) -> dict[str, Any]:
    """The model card's fields: what the caller gave, else what the model's own files recorded."""
    out = {"shipped_by": __version__}
    out.update({k: v for k, v in recorded.items() if v is not None})
    out.update({k: v for k, v in (card or {}).items() if v is not None})
    return out


# What a classifier's best epoch measured on its validation split (the checkpoint's ``metrics``).
VALIDATION_KEYS = ("epoch", "val_auc", "val_phi_mae_deg")


def _validation(metrics: Any) -> dict[str, Any] | None:
    if not isinstance(metrics, dict):
        return None
    return {key: metrics[key] for key in VALIDATION_KEYS if key in metrics} or None


def _run_record(source: str | os.PathLike) -> dict[str, Any]:
    """The ``run.json`` of the run folder a policy zip sits in (empty when there is none)."""
    path = Path(source).parent / "run.json"
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def _write_entry(target_dir: Path, name: str, entry: dict[str, Any]) -> None:
    path = target_dir / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        manifest = {"format": MANIFEST_FORMAT, "files": {}}
    manifest["files"][name] = entry
    manifest["files"] = dict(sorted(manifest["files"].items()))
    atomic_write_json(path, manifest)


# -- classifier --------------------------------------------------------------------------
def ship_classifier(
    source: str | os.PathLike,
    target_dir: Path = TARGET,
    card: dict[str, Any] | None = None,
    env_id: str | None = None,
) -> Path:
    """Ship a classifier checkpoint as ``leaknet.pt``.

    Parameters
    ----------
    source : path-like
        A ``best.pt`` (or an already shipped file, to ship it again).
    card : dict, optional
        Model-card fields (``config``, ``data``, ``train_time_s``, ``results``...).
    env_id : str, optional
        The env id of its training data, for checkpoints whose dataset recorded none.
    """
    import torch

    from leakgym.io.formats import format_block
    from leakgym.learned.checkpoint import FORMAT_NAME, FORMAT_VERSION, READS, load_model, read_checkpoint
    from leakgym.provenance import provenance

    blob = Path(source).read_bytes()
    data = _validated_path(blob, ".pt", read_checkpoint)
    data.pop("training", None)
    dataset = data.get("dataset")
    if isinstance(dataset, dict) and dataset.get("path"):
        data["dataset"] = {**dataset, "path": Path(dataset["path"]).name}
    recorded = data.get("provenance") or (dataset.get("provenance") if isinstance(dataset, dict) else None)
    if recorded is None:
        if env_id is None:
            raise CheckpointError(f"{os.fspath(source)!r}: its dataset recorded no env id; pass --env-id")
        from leakgym.envs.config import build_config
        from leakgym.envs.registry import env_info

        recorded = provenance(env_id, build_config(version=env_info(env_id).version))
        recorded.update(leakgym_version=data.get("leakgym_version"), physics_digest=None)  # not recorded then
    data = {**data, **format_block(FORMAT_NAME, FORMAT_VERSION, READS), "provenance": recorded}
    buffer = io.BytesIO()
    torch.save(data, buffer)
    out = buffer.getvalue()
    _validated_path(out, ".pt", load_model)  # the weights load into the stored architecture
    target = target_dir / PRETRAINED["classifier"]
    atomic_write_bytes(target, out)
    entry = {
        "kind": "classifier",
        "sha256": _sha256(out),
        "source_sha256": _sha256(blob),
        "bytes": len(out),
        "env_id": recorded.get("env_id"),
        "implementation_options": recorded.get("implementation_options"),
        "physics_digest": recorded.get("physics_digest"),
        "trained_with": data.get("leakgym_version"),
        "threshold": float(data["detector"]["threshold"]),
        "validation": _validation(data.get("metrics")),
        "card": _card(card, train_time_s=(data.get("metrics") or {}).get("elapsed_s")),
    }
    _write_entry(target_dir, target.name, entry)
    return target


# -- policy ------------------------------------------------------------------------------
def _plain_policy_kwargs(field: Any, train_kwargs: dict[str, Any]) -> dict[str, Any]:
    """SB3's pickled ``policy_kwargs`` as plain JSON; refuses what plain JSON cannot hold (an
    activation other than SB3's default tanh)."""
    activation = str(train_kwargs.get("activation_fn", "tanh"))
    if activation != "tanh":
        raise CheckpointError(
            f"policy_kwargs.activation_fn={activation!r}: only the default tanh ships without a pickle"
        )
    readable = {k: v for k, v in (field or {}).items() if not k.startswith(":") and k != "activation_fn"}
    return json.loads(json.dumps(readable))


def strip_policy_zip(blob: bytes, detector_sha256: str | None) -> bytes:
    """The zip ``blob`` with its pickled fields dropped or rebuilt (module docstring) and
    ``detector_sha256``, the provenance and the metadata format added to its metadata."""
    import numpy as np
    from gymnasium import spaces
    from stable_baselines3.common.save_util import data_to_json

    from leakgym.envs.build import env_detector
    from leakgym.envs.config import build_config
    from leakgym.envs.core import InspectionCore
    from leakgym.io.formats import format_block
    from leakgym.provenance import provenance

    from .speed.checkpoint import FORMAT_NAME, FORMAT_VERSION, META_KEY, READS
    from .speed.config import algorithm_class
    from .speed.residual import augmented_space

    with zipfile.ZipFile(io.BytesIO(blob)) as archive:
        entries = {info.filename: archive.read(info.filename) for info in archive.infolist()}
        stamps = {info.filename: info.date_time for info in archive.infolist()}
    data = json.loads(entries["data"])
    meta = data[META_KEY]
    config = build_config(meta["env_config"])
    low, high = InspectionCore(1, config, env_detector("matched_filter", config)).observation_bounds()
    space = spaces.Box(low, high, dtype=np.float32)
    if meta.get("residual"):
        space = augmented_space(space)
    algo = algorithm_class(meta.get("algo", ""))
    rebuilt = json.loads(
        data_to_json(
            {
                "policy_class": algo.policy_aliases[meta.get("policy", "MlpPolicy")],
                "observation_space": space,
                "action_space": spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32),
            }
        )
    )
    hyper = meta.get("hyperparams", {})
    kwargs = meta.get("train_config", {}).get("policy_kwargs", {})
    for key, value in list(data.items()):
        if not (isinstance(value, dict) and ":serialized:" in value):
            continue
        if key in SB3_REQUIRED:
            # Only what SB3's loader reads: the readable copies of the class's attributes hold
            # memory addresses, which would make the same source ship to other bytes.
            data[key] = {k: rebuilt[key][k] for k in (":type:", ":serialized:")}
        elif key == "policy_kwargs":
            data[key] = _plain_policy_kwargs(value, kwargs)
        elif key == "clip_range":
            data[key] = float(hyper.get("clip_range", 0.2))
        elif key in ("lr_schedule",):
            del data[key]  # SB3 rebuilds it from learning_rate
        else:
            data[key] = None  # episode state and buffer classes: SB3 resets or defaults them
    data[META_KEY] = {
        **meta,
        **format_block(FORMAT_NAME, FORMAT_VERSION, READS),
        "detector_sha256": detector_sha256,
        "provenance": meta.get("provenance")
        or {
            **provenance(meta["env_id"], config),
            "leakgym_version": meta.get("leakgym_version"),
            "physics_digest": None,
        },
    }
    entries["data"] = json.dumps(data, indent=4).encode()
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, payload in entries.items():
            # The source's timestamps, not the clock's: the same source ships to the same bytes.
            info = zipfile.ZipInfo(name, date_time=stamps[name])
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, payload)
    return out.getvalue()


def ship_policy(
    source: str | os.PathLike,
    target_dir: Path = TARGET,
    card: dict[str, Any] | None = None,
    trained_detector_sha256: str | None = None,
) -> Path:
    """Ship a policy zip as ``ppo.zip`` (module docstring).

    Parameters
    ----------
    trained_detector_sha256 : str, optional
        SHA-256 of the detector file the policy was trained with, for a policy whose metadata
        recorded none; it must be the shipped LeakNet's, before or after shipping.

    Raises
    ------
    CheckpointError
        If it does not load against its environment's spaces, if it was trained with a detector
        other than the one it would run with, or if pickled fields remain that are not SB3's three.
    """
    import numpy as np
    from gymnasium import spaces
    from stable_baselines3 import PPO, SAC

    from leakgym.envs.build import env_detector
    from leakgym.envs.config import build_config
    from leakgym.envs.core import InspectionCore

    from .speed.checkpoint import _pickled_fields, load_model, meta_of, read_policy_bytes
    from .speed.residual import augmented_space

    blob = read_policy_bytes(source)  # read once: what is checked is what is stripped
    meta = meta_of(blob, source)
    detector = meta.get("detector", "matched_filter")
    sha, known = None, {None}
    if detector == "pretrained" or (isinstance(detector, dict) and detector.get("kind") == "pretrained"):
        from leakgym.shipped import verify_pretrained

        entry = verify_pretrained(target_dir / PRETRAINED["classifier"])
        sha = entry["sha256"]
        known = {sha, entry.get("source_sha256")} - {None}  # the shipped file, or the file it was shipped from
    elif (detector.get("kind") if isinstance(detector, dict) else detector) not in (
        None,
        "matched_filter",
        "input_reconstruction",
    ):  # a built-in detector, named or given as a spec with its settings
        raise CheckpointError(
            f"{os.fspath(source)!r} runs with detector {detector!r}: a shipped policy runs with a shipped "
            "detector (pretrained, matched_filter or input_reconstruction)"
        )
    recorded = meta.get("detector_sha256") or trained_detector_sha256
    if recorded is not None and recorded not in known:
        raise CheckpointError(
            f"{os.fspath(source)!r} was trained with the detector of SHA-256 {recorded}, "
            f"the one it would ship with is {sha}: ship the classifier it was trained with first"
        )
    out = strip_policy_zip(blob, sha)
    config = build_config(meta["env_config"])

    def check(path: Path) -> None:
        low, high = InspectionCore(1, config, env_detector("matched_filter", config)).observation_bounds()
        space = spaces.Box(low, high, dtype=np.float32)
        load_model(path, augmented_space(space) if meta.get("residual") else space, data=out)
        left = sorted(set(_pickled_fields(out)) - set(SB3_REQUIRED))
        if left:
            raise CheckpointError(f"pickled fields remain after stripping: {left}")
        plain = {"ppo": PPO, "sac": SAC}[meta.get("algo", "ppo")].load(path, device="cpu")
        plain.predict(np.zeros(plain.observation_space.shape, dtype=np.float32), deterministic=True)

    _validated_path(out, ".zip", check)
    target = target_dir / PRETRAINED["policy"]
    atomic_write_bytes(target, out)
    _write_entry(
        target_dir,
        target.name,
        {
            "kind": "policy",
            "sha256": _sha256(out),
            "source_sha256": _sha256(blob),
            "bytes": len(out),
            "env_id": meta.get("env_id"),
            "implementation_options": meta_of(out, target)["provenance"]["implementation_options"],
            "detector": detector,
            "detector_sha256": sha,
            "trained_detector_sha256": recorded,
            "trained_with": meta.get("leakgym_version"),
            "timesteps": meta.get("num_timesteps"),
            "card": _card(card, train_time_s=_run_record(source).get("wall_time_s")),
        },
    )
    return target


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m leakgym_agents.ship", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("kind", choices=sorted(PRETRAINED))
    parser.add_argument("source", help="best.pt of a classifier run, or a policy zip")
    parser.add_argument("--config", default=None, help="the config it was trained by (model card)")
    parser.add_argument("--data", default=None, help="the dataset it was trained on (model card)")
    parser.add_argument("--commit", default=None, help="the commit it was trained at (model card)")
    parser.add_argument("--train-time-s", type=float, default=None, help="training wall time, s (model card)")
    parser.add_argument(
        "--results",
        action="append",
        default=None,
        help="name of a result file in benchmarks/results/ holding its figures (repeatable; model card)",
    )
    parser.add_argument("--env-id", default=None, help="classifier only: env id of data that recorded none")
    parser.add_argument(
        "--trained-detector-sha256",
        default=None,
        help="policy only: SHA-256 of the detector file it was trained with, where its metadata recorded none",
    )
    args = parser.parse_args(argv)
    card = {
        "commit": args.commit,
        "config": args.config,
        "data": args.data,
        "train_time_s": args.train_time_s,
        "results": [Path(name).stem for name in args.results] if args.results else None,
    }
    try:
        if args.kind == "classifier":
            target = ship_classifier(args.source, card=card, env_id=args.env_id)
        else:
            target = ship_policy(args.source, card=card, trained_detector_sha256=args.trained_detector_sha256)
    except CheckpointError as exc:
        parser.error(str(exc))
    print(f"wrote {target} ({target.stat().st_size / 1024:.0f} KiB) and its entry in {target.parent / MANIFEST}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
