"""Copy trained models into the package (``leakgym/pretrained/``), stripped of training state.

    python -m leakgym_agents.ship classifier runs/classifier_v1/best.pt
    python -m leakgym_agents.ship policy runs/policy/ppo_v4_pretrained/leakgym-PipeInspection-v4.zip

The classifier loses its optimiser, scheduler and generator states (what ``--resume``
needs, not inference) and keeps its config, normalisation, threshold and metrics; the
dataset path is reduced to the folder name, so no machine's paths ship. The policy zip is
read once, checked to load against its environment's spaces and copied as it is. Each file's command
is in ``leakgym/pretrained/README.md``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from leakgym.io.atomic import atomic_write_bytes
from leakgym.learned.checkpoint import read_checkpoint, save_checkpoint
from leakgym.shipped import PRETRAINED

TARGET = Path(__file__).resolve().parent.parent / "leakgym" / "pretrained"


def ship_classifier(source: str | os.PathLike, target_dir: Path = TARGET) -> Path:
    data = read_checkpoint(source)  # validates format, version and weights
    data.pop("training", None)
    data.pop("format", None)
    data.pop("leakgym_version", None)
    if isinstance(data.get("dataset"), dict) and data["dataset"].get("path"):
        data["dataset"] = {**data["dataset"], "path": Path(data["dataset"]["path"]).name}
    target = target_dir / PRETRAINED["classifier"]
    save_checkpoint(target, data)
    return target


def ship_policy(source: str | os.PathLike, target_dir: Path = TARGET) -> Path:
    import numpy as np
    from gymnasium import spaces

    from leakgym.detectors.factory import make_detector
    from leakgym.envs.config import build_config
    from leakgym.envs.core import InspectionCore

    from .speed.checkpoint import load_model, meta_of, read_policy_bytes
    from .speed.residual import augmented_space

    data = read_policy_bytes(source)  # read once: what is checked is what is copied
    meta = meta_of(data, source)
    config = build_config(meta["env_config"])
    low, high = InspectionCore(1, config, make_detector("matched_filter", config.simulator)).observation_bounds()
    space = spaces.Box(low, high, dtype=np.float32)
    load_model(
        source, augmented_space(space) if meta.get("residual") else space, data=data
    )  # refuses what would not load
    target = target_dir / PRETRAINED["policy"]
    atomic_write_bytes(target, data)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m leakgym_agents.ship", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("kind", choices=sorted(PRETRAINED))
    parser.add_argument("source", help="best.pt of a classifier run, or a policy zip")
    args = parser.parse_args(argv)
    target = (ship_classifier if args.kind == "classifier" else ship_policy)(args.source)
    print(f"wrote {target} ({target.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
