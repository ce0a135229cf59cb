"""How far sampled leaks push the drum, under v0 and v1 (the table of docs/physics.md, section 7.11).

Static part: every leak of ``--sections`` sampled sections, its static tilt demand
``mu F R / K`` (``leakgym.physics.envelope_check``) and, with v1's envelope, the static
tilt it reaches. Dynamic part: ``--passes`` robots each drive over one sampled leak (with
its joint when the leak sits on one) at a uniform speed in [0.1, 1.3] m/s, full noise;
half of the robots at [0.1, 0.3] m/s stop on the leak and wait 0.5 s. The peak tilt and the
Eq. 13 spring forces at the sensors are taken from the drum state after every sample.

It prints the figures and writes them, with the command, the commit and the machine, to
``benchmarks/results/physics_envelope.json``; ``python -m benchmarks.report`` renders the
page's table from that file. ``--quick`` runs a few sections and passes and writes nothing.

    python benchmarks/physics_envelope.py --sections 30000 --passes 2000
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

from leakgym.envs.config import build_config
from leakgym.physics import contact, envelope_check
from leakgym.physics.drum import sensor_forces
from leakgym.simulator import BatchSimulator

if __package__:  # imported, or python -m benchmarks.physics_envelope
    from ._result import write_result
else:  # python benchmarks/physics_envelope.py: this folder is on sys.path
    from _result import write_result


def static_figures(version: str, sections: int, seed: int) -> dict:
    params = build_config(version=version).simulator
    sample = envelope_check.sample_leaks(params, sections, np.random.default_rng(seed))
    demand = envelope_check.static_tilt_demand(params, sample)
    tilt = envelope_check.static_tilt(params, demand)
    preload = params.sensor.preload
    deg = np.degrees
    return dict(
        version=version,
        leaks=demand.size,
        at_joint=float(sample.at_joint.mean()),
        demand_gt5=float((deg(demand) > 5).mean()),
        demand_gt10=float((deg(demand) > 10).mean()),
        demand_gt20=float((deg(demand) > 20).mean()),
        demand_max_deg=float(deg(demand).max()),
        demand_median_deg=float(np.median(deg(demand))),
        sensor_past_preload=float((envelope_check.sensor_force_at(params, demand) > preload).mean()),
        tilt_max_deg=float(deg(tilt).max()),
        tilt_gt5=float((deg(tilt) > 5).mean()),
        sensor_past_preload_env=float((envelope_check.sensor_force_at(params, tilt) > preload).mean()),
    )


def _pass_scenarios(params, n, rng):
    """``n`` one-leak scenarios from sampled sections (a joint kept when the leak sits on it)."""
    out, leak_x = [], []
    while len(out) < n:
        sc = params.sample_scenario(rng)
        rows = sc.features[sc.features[:, contact.COL_KIND] != contact.FEATURE_NONE]
        for leak in sc.leaks:
            near = rows[
                (np.abs(rows[:, contact.COL_POSITION] - leak[contact.COL_POSITION]) < 0.2)
                & (rows[:, contact.COL_KIND] == contact.FEATURE_JOINT)
            ]
            table = np.zeros((params.scenario.max_features, rows.shape[1]))
            keep = np.vstack([leak[None], near])
            keep = keep[np.argsort(keep[:, contact.COL_POSITION])]
            table[: keep.shape[0]] = keep
            out.append(dataclasses.replace(sc, features=table))
            leak_x.append(leak[contact.COL_POSITION])
            if len(out) == n:
                break
    return out, np.asarray(leak_x)


def _stopping_distance(params, speed):
    """Distance the speed loop travels after a zero command from ``speed`` (kernel's Euler law)."""
    h, tau, amax = params.timing.substep_s, params.robot.speed_time_constant_s, params.robot.max_acceleration
    v, s = speed.copy(), np.zeros_like(speed)
    for _ in range(5000):
        accel = np.clip(-v / tau, -amax, amax)
        s += h * v
        v += h * accel
    return s


def dynamic_figures(version: str, passes: int, seed: int) -> dict:
    params = build_config(version=version).simulator
    rng = np.random.default_rng(seed)
    scenarios, leak_x = _pass_scenarios(params, passes, rng)
    stop = np.arange(passes) % 2 == 1
    speed = np.where(stop, rng.uniform(0.1, 0.3, passes), rng.uniform(0.1, 1.3, passes))
    sim = BatchSimulator(params, passes, samples_per_step=1)
    start = leak_x - 0.06
    for i, sc in enumerate(scenarios):
        sim.load(i, sc, position=float(start[i]), speed=float(speed[i]))
    brake_at = leak_x - _stopping_distance(params, speed)
    command = speed / params.robot.max_speed
    n_steps = int(math.ceil(0.12 / 0.1 / params.timing.sample_period_s)) + 500
    peak_tilt = np.zeros(passes)
    low = np.full(passes, np.inf)
    high = np.full(passes, -np.inf)
    drum = params.drum
    for _ in range(n_steps):
        c = np.where(stop & (sim.position >= brake_at), 0.0, command)
        sim.step(c)
        state = sim.drum_state
        peak_tilt = np.maximum(peak_tilt, np.hypot(state[:, 0], state[:, 2]))
        y = sensor_forces(state, drum)
        low = np.minimum(low, y.min(axis=1))
        high = np.maximum(high, y.max(axis=1))
    deg = np.degrees(peak_tilt)
    preload = params.sensor.preload
    held = np.degrees(np.hypot(sim.drum_state[stop, 0], sim.drum_state[stop, 2]))
    return dict(
        version=version,
        passes=passes,
        spun_over=float((deg > 90).mean()),
        tilt_gt5=float((deg > 5).mean()),
        tilt_gt10=float((deg > 10).mean()),
        tilt_max_deg=float(deg.max()),
        tilt_median_deg=float(np.median(deg)),
        sensor_lifted=float((low < -preload).mean()),
        sensor_past_preload_abs=float(((low < -preload) | (high > preload)).mean()),
        stopped_held_median_deg=float(np.median(held)),
        sensor_force_max=float(max(high.max(), -low.min())),
    )


RESULT_NAME = "physics_envelope"
QUICK_SIZES = {"sections": 300, "passes": 40}


def envelope_figures(sections: int, passes: int, seed: int) -> dict:
    """The result file's payload: the static and dynamic figures of v0 and v1, and the model's constants."""
    payload = {"kind": "physics_envelope", "sections": sections, "passes": passes, "seed": seed}
    payload["static"] = {v: static_figures(v, sections, seed) for v in ("v0", "v1")}
    payload["dynamic"] = {v: dynamic_figures(v, passes, seed) for v in ("v0", "v1")}
    constants = {}
    for version in ("v0", "v1"):
        params = build_config(version=version).simulator
        constants[version] = dict(
            envelope=bool(params.contact.membrane_detach or params.contact.end_stop),
            preload_N=float(params.sensor.preload),
            sensor_force_limit_N=float(params.drum.sensor_stiffness * params.drum.sensor_radius),
        )
    payload["constants"] = constants
    return payload


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sections", type=int, default=30_000)
    parser.add_argument("--passes", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK_SIZES['sections']} sections, {QUICK_SIZES['passes']} passes; print only, write no result file",
    )
    parser.add_argument("--out", type=Path, default=None, help="folder of the result file (default benchmarks/results)")
    args = parser.parse_args(argv)
    if args.sections < 1:
        parser.error(f"--sections must be at least 1, got {args.sections}")
    if args.passes < 2:  # every second pass stops on its leak
        parser.error(f"--passes must be at least 2, got {args.passes}")
    sections, passes = (QUICK_SIZES["sections"], QUICK_SIZES["passes"]) if args.quick else (args.sections, args.passes)
    start = time.perf_counter()
    payload = envelope_figures(sections, passes, args.seed)
    payload["wall_s"] = round(time.perf_counter() - start, 1)
    for part in ("static", "dynamic"):
        for figures in payload[part].values():
            print(figures)
    print(f"wall {payload['wall_s']} s")
    if not args.quick:
        command = " ".join(["python benchmarks/physics_envelope.py", *(sys.argv[1:] if argv is None else argv)])
        print(f"wrote {write_result(RESULT_NAME, payload, command, directory=args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
