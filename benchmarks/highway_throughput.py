"""Highway simulator throughput: our vmapped JAX env vs highway-env, side by side in one run.

Measures env-steps/s of `highway_driving` at 1, 64 and 1024 vmapped envs with 0, 20 and 50
traffic vehicles (one jitted `lax.scan` of `vmap(step)`, compile excluded), and, in the same
run, highway-env's continuous-action `highway-v0` at dt = 0.1 s (simulation_frequency =
policy_frequency = 10, one simulation frame per step) with the same vehicle counts. Prints one
JSON object with both and the ratios ours / highway-env.

highway-env is an optional benchmark-only dependency (`pip install highway-env`). When it is
not importable here, pass `--highway-env-python PATH` (or set HIGHWAY_ENV_PYTHON) to an
interpreter that has it: this script re-runs itself there with `--highway-env-only`, which
needs neither jax nor this project.

With `--host-devices N` (default 2 on a multi-core machine) XLA:CPU exposes N host devices and
the batch is also measured sharded across them ("ours_sharded"): one XLA:CPU program runs its
fusions on one thread, so sharding the env batch is how a single process uses several cores.
The persistent compilation cache is off, so `first_call_s` includes a real compile.

    python -m benchmarks.highway_throughput [--out results.json]
    python benchmarks/highway_throughput.py [--out results.json]   # the same

Only the standard library is imported at the top: `--highway-env-only` runs without jax.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from types import ModuleType

if __package__:
    from benchmarks import _lists
else:  # `python benchmarks/highway_throughput.py`, here or in highway-env's venv
    import _lists

N_ENVS = (1, 64, 1024)
N_TRAFFIC = (0, 20, 50)


def _parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n-envs", type=_counts(1), default=list(N_ENVS), help="e.g. 1,64,1024")
    p.add_argument("--n-traffic", type=_counts(0), default=list(N_TRAFFIC), help="e.g. 0,20,50")
    p.add_argument("--env-steps", type=int, default=100_000, help="env-steps per timed call")
    p.add_argument("--repeats", type=int, default=3, help="timed calls (best is reported)")
    p.add_argument("--hw-steps", type=int, default=300, help="highway-env steps per count")
    p.add_argument("--highway-env-python", default=os.environ.get("HIGHWAY_ENV_PYTHON"))
    p.add_argument("--skip-highway-env", action="store_true")
    p.add_argument("--host-devices", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--highway-env-only", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--out", default=None, help="also write the JSON here")
    return p.parse_args()


def _counts(minimum: int) -> Callable[[str], list[int]]:
    """An argparse type: comma-separated integers ≥ `minimum` (`_lists`, which imports
    nothing but the standard library: this parser also runs in highway-env's venv)."""

    def parse(text: str) -> list[int]:
        try:
            return _lists.counts(text, minimum)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected integers ≥ {minimum} separated by commas, got {text!r}"
            ) from None

    return parse


def _common_module() -> ModuleType:
    """`benchmarks._common`, imported only when needed (it imports jax)."""
    if __package__:
        from benchmarks import _common
    else:  # `python benchmarks/highway_throughput.py`: this folder is sys.path[0]
        import _common
    return _common


# ----- highway-env (no jax needed) -------------------------------------------------------


def bench_highway_env(counts: list[int], n_steps: int, seed: int = 0) -> dict:
    """Steps/s of highway-env's continuous-action highway at dt = 0.1 s (step() time only)."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the envs)
    import numpy as np

    rows = []
    for n in counts:
        config = {
            "action": {"type": "ContinuousAction"},
            "simulation_frequency": 10,
            "policy_frequency": 10,
            "vehicles_count": n,
            "lanes_count": 3,
            "duration": 10**6,
        }
        env = gym.make("highway-v0", config=config)
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        elapsed, steps, resets = 0.0, 0, 0
        while steps < n_steps:
            action = rng.uniform(-1, 1, size=2).astype(np.float32)
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(action)
            elapsed += time.perf_counter() - t0
            steps += 1
            if terminated or truncated:
                env.reset()
                resets += 1
        env.close()
        rows.append({"n_traffic": n, "steps_per_s": steps / elapsed, "resets": resets})
    import highway_env as hw

    return {"version": getattr(hw, "__version__", "unknown"), "rows": rows}


def _highway_env_results(args: argparse.Namespace, counts: list[int]) -> dict | None:
    if args.skip_highway_env:
        return None
    try:
        import highway_env  # noqa: F401

        return bench_highway_env(counts, args.hw_steps)
    except ImportError:
        pass
    if not args.highway_env_python:
        print(
            "highway-env not importable; pass --highway-env-python or --skip-highway-env",
            file=sys.stderr,
        )
        return None
    cmd = [
        args.highway_env_python,
        os.path.abspath(__file__),
        "--highway-env-only",
        "--n-traffic",
        ",".join(map(str, counts)),
        "--hw-steps",
        str(args.hw_steps),
    ]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


# ----- ours ------------------------------------------------------------------------------


def bench_ours(n_envs: int, n_traffic: int, env_steps: int, repeats: int, devices=None) -> dict:
    """Steps/s of jit(scan(vmap(step))) on `highway_driving`, compile time excluded."""
    import jax
    import jax.numpy as jnp

    from std3_jax.runtime import run_sharding
    from std3_jax_envs.highway import make_driving

    _common = _common_module()

    env = make_driving(n_traffic=n_traffic)
    length = max(20, min(2000, env_steps // n_envs))
    keys = jax.random.split(jax.random.PRNGKey(0), n_envs)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (n_envs, 2), minval=-1.0, maxval=1.0)
    reset = jax.jit(jax.vmap(env.reset))

    def roll(state, actions):
        def body(s, _):
            return jax.vmap(env.step)(s, actions), None

        return jax.lax.scan(body, state, None, length=length)[0]

    if devices is not None:
        sharding = run_sharding(devices)  # the env axis split over the devices
        keys, actions = jax.device_put((keys, actions), sharding)
        roll_fn = jax.jit(roll, out_shardings=sharding)
    else:
        roll_fn = jax.jit(roll)
    state = reset(keys)
    if devices is not None:
        state = jax.device_put(state, sharding)
    timing = _common.time_jitted(
        roll_fn, (state, actions), repeats=repeats, next_args=lambda out, args: (out, args[1])
    )
    return {
        "n_envs": n_envs,
        "n_traffic": n_traffic,
        "slots": env.n_slots,
        "steps_per_call": length,
        "steps_per_s": n_envs * length / timing.best_s,
        "first_call_s": timing.compile_s + timing.warmup_s,  # compile + one call
        "finite": bool(jnp.all(jnp.isfinite(timing.output.obs))),
    }


def main() -> None:
    args = _parse()
    counts = args.n_traffic
    if args.highway_env_only:
        print(json.dumps(bench_highway_env(counts, args.hw_steps)))
        return
    _common = _common_module()
    _common.setup_process(host_devices=max(1, args.host_devices), compilation_cache=False)
    import jax

    from std3_jax.provenance import machine_info

    # highway-env first: its numbers do not depend on our jit state.
    hw = _highway_env_results(args, counts)
    ours, sharded = [], []
    cpu_devices = jax.devices("cpu")
    for n_traffic in counts:
        for n_envs in args.n_envs:
            row = bench_ours(n_envs, n_traffic, args.env_steps, args.repeats)
            ours.append(row)
            print(json.dumps({"ours": row}), file=sys.stderr)
            n_dev = len(cpu_devices)
            if n_dev > 1 and n_envs % n_dev == 0 and n_envs >= 64:
                row = bench_ours(n_envs, n_traffic, args.env_steps, args.repeats, cpu_devices)
                row["devices"] = n_dev
                sharded.append(row)
                print(json.dumps({"ours_sharded": row}), file=sys.stderr)

    result = {
        "machine": {**machine_info(), "host_devices": len(cpu_devices)},
        "ours": ours,
        "ours_sharded": sharded,
        "highway_env": hw,
    }
    if hw is not None:
        base = {r["n_traffic"]: r["steps_per_s"] for r in hw["rows"]}
        result["ratios"] = [
            {
                "n_envs": r["n_envs"],
                "n_traffic": r["n_traffic"],
                "sharded": name == "ours_sharded",
                "ours_over_highway_env": r["steps_per_s"] / base[r["n_traffic"]],
            }
            for name in ("ours", "ours_sharded")
            for r in result[name]
            if r["n_traffic"] in base
        ]
    target = [r for r in ours if r["n_envs"] == 1024 and r["n_traffic"] == 20]
    target_sh = [r for r in sharded if r["n_envs"] == 1024 and r["n_traffic"] == 20]
    if target:
        summary = {"single_device_steps_per_s": target[0]["steps_per_s"]}
        if target_sh:
            summary["sharded_steps_per_s"] = target_sh[0]["steps_per_s"]
        best = max(summary.values())
        summary["meets_1e5"] = best >= 1e5
        if hw is not None and 20 in {r["n_traffic"] for r in hw["rows"]}:
            hw20 = next(r["steps_per_s"] for r in hw["rows"] if r["n_traffic"] == 20)
            summary["ratio_vs_highway_env"] = best / hw20
            summary["meets_1000x"] = best / hw20 >= 1000
        result["target_1024_envs_20_vehicles"] = summary
    _common.emit_json(result, args.out)


if __name__ == "__main__":
    main()
