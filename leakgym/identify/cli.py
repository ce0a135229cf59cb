"""``train.py identify``: recordings in, an env config overlay and an identification report out."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..config.checks import ConfigError
from ..envs.config import ENV_VERSIONS, LATEST_VERSION
from ..progname import program_name


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=program_name("identify"),
        description="Calibrate the simulator to a robot: read its recordings (CSV, NPZ, HDF5 or MATLAB .mat), "
        "fit the drum from taps at rest (second-order fits, then nonlinear least squares) and the noise model "
        "from leak-free constant-speed runs (Welch spectra, Whittle likelihood). Writes OUT/identified.yaml (an "
        "env config overlay), OUT/report.json (values, 95%% intervals, what was not identified) and figures "
        "(measured against simulated responses and spectra, residuals).",
        epilog="Recordings at rest whose response stands far above the noise are taps; the others are noise runs. "
        "Use the overlay with gym.make(ID, config='OUT/identified.yaml'), 'simulator: OUT/identified.yaml' in a "
        "dataset config, 'train.py inspect --config OUT/identified.yaml' or "
        "'train.py policy --set env_kwargs.config=OUT/identified.yaml'. "
        "Example: python train.py identify --recordings examples/recording_example.csv --out out/identified",
    )
    parser.add_argument(
        "--recordings",
        nargs="+",
        required=True,
        metavar="FILE",
        help="recording files (examples/recording_example.csv: the shipped simulated example, from any folder)",
    )
    parser.add_argument("--out", required=True, help="output directory (created)")
    parser.add_argument(
        "--version",
        default=LATEST_VERSION,
        choices=ENV_VERSIONS,
        help=f"env version whose settings are the base (default {LATEST_VERSION})",
    )
    parser.add_argument("--config", default=None, help="env YAML merged over the version's settings first")
    parser.add_argument(
        "--column",
        action="append",
        default=[],
        metavar="FIELD=NAME",
        help="map a field (time, force_a, force_b, speed, position, leak_position, leak_phi) to a file column "
        "(repeatable), e.g. --column 'force_a=FSR1 [N]'",
    )
    parser.add_argument(
        "--convert-units", action="store_true", help="convert non-SI units (kN, mN, ms, mm/s) instead of refusing"
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


def main(argv: list[str] | None = None) -> int:
    from ..recordings import read_recordings
    from ..shipped import resolve_example
    from .pipeline import identify, write_overlay, write_report

    args = build_parser().parse_args(argv)
    name = program_name("identify")
    say = (lambda line: None) if args.quiet else (lambda line: print(line, flush=True))
    try:
        columns = {}
        for item in args.column:
            field, sep, column = item.partition("=")
            if not sep or not field or not column:
                raise ConfigError(f"--column {item!r} must be FIELD=NAME")
            columns[field.strip()] = column
        recordings = []
        for path in args.recordings:
            read = read_recordings(resolve_example(path), columns=columns or None, convert_units=args.convert_units)
            say(f"read {path}: {len(read)} recording(s)")
            recordings += read
        result = identify(recordings, version=args.version, config=args.config, progress=say)
        out = Path(args.out)
        write_overlay(result, out / "identified.yaml")
        paths = write_report(result, out, figures=not args.no_figures)
    except ConfigError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    say(f"wrote {out / 'identified.yaml'}")
    for path in paths:
        say(f"wrote {path}")
    return 0
