"""What a first run costs before it trains: `python -m std3_jax.train` on an env, cold.

For each env, a fresh process runs the CLI (`--variant`, `--seeds`, default backend and
preset) with an empty compile cache, then again with the cache the first one filled.
Each time it records the process's wall time until the CLI says "compiled in … s" (start-up,
env build, the warm-up compiled and run, and the training program compiled, the two at
once) and that figure itself (the training program's trace, lowering and compile), then
stops the process: training itself is not timed.

    python -m benchmarks.first_run [--envs hopper,walker2d,ant] [--variant td3,std3_c_lin]
        [--seeds 2] [--out FILE]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from typing import Any

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/first_run.py`: this folder is sys.path[0]
    import _common

COMPILED = re.compile(r"compiled in ([0-9.]+) s")
TIMEOUT_S = 900.0


def time_to_training(argv: list[str], cache: str) -> dict[str, Any]:
    """Run the CLI with `argv` and the compile cache in `cache` (XDG_CACHE_HOME) until it
    says "compiled in"; its wall time until then and the figure it printed."""
    env = _common.subprocess_env(XDG_CACHE_HOME=cache)
    command = [sys.executable, "-u", "-m", "std3_jax.train", *argv]
    start = time.perf_counter()
    process = subprocess.Popen(
        command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines = []
    try:
        assert process.stdout is not None
        for line in process.stdout:
            lines.append(line.rstrip())
            found = COMPILED.search(line)
            if found:
                return {
                    "until_training_s": round(time.perf_counter() - start, 1),
                    "compile_s": float(found.group(1)),
                }
            if time.perf_counter() - start > TIMEOUT_S:
                break
        raise RuntimeError(f"{' '.join(argv)}: no 'compiled in' line; last: {lines[-5:]}")
    finally:
        process.kill()
        process.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="hopper,walker2d,ant")
    parser.add_argument("--variant", default="td3,std3_c_lin")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args()
    import std3_jax_envs as envs  # the registry, without starting JAX's backend

    names = _common.choose_names(parser, args.envs, list(envs.registered_names()), "--envs")
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    from std3_jax.provenance import machine_info

    report: dict[str, Any] = {
        "benchmark": "first_run",
        "machine": machine_info(),
        "variant": args.variant,
        "seeds": args.seeds,
        "envs": {},
    }
    for name in names:
        with tempfile.TemporaryDirectory() as work:
            cache = os.path.join(work, "cache")
            argv = ["--env", name, "--variant", args.variant, "--seeds", str(args.seeds)]
            argv += ["--out", os.path.join(work, "run"), "--no-progress", "--overwrite"]
            cold = time_to_training(argv, cache)
            cached = time_to_training(argv, cache)
        report["envs"][name] = {"cold": cold, "cached": cached}
        print(f"{name}: cold {cold}, cached {cached}", file=sys.stderr, flush=True)
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
