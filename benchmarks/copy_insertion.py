"""What XLA:CPU's region analysis in copy insertion does to one training chunk.

Each env step inserts a transition into the replay buffer (an in-place
`dynamic-update-slice` per field) and then samples a batch from it (a gather). XLA:CPU
fuses a copy of the insert into some of the gathers, which then read the buffer as it was
before the insert; its default copy insertion cannot prove that those reads come before
the in-place write, so it copies each such field, every step (twice, at the loop body's
entry and before the write). `--xla_cpu_copy_insertion_use_region_analysis=true`, which
the CLI and the benchmarks set (`runtime.use_xla_cpu_flags`), proves it.

Per setting (`default`: the flag false, XLA's default; `region_analysis`: true), each
variant and each run-set size, a fresh process on one XLA device compiles the vmapped
`train_chunk` of the peers' setup (pendulum, 400×300, batch 100, buffer 2e5, 1 000 env
steps per chunk), counts the copies of buffer-sized arrays in the compiled program, runs
one chunk, then times `--chunks` more, and hashes the final state. The settings run in
turn (A B A B …) `--rounds` times, so a drift of a shared machine hits both alike.

Prints one JSON document: per row the compile time, the buffer copies, the median chunk
time and env-steps/s over the runs, the state's hash; per variant and size the median of
the paired time ratios and whether both settings ended in the same state bit for bit.

    python -m benchmarks.copy_insertion [--variants td3,std3_c_fix] [--seeds 1,4]
        [--rounds 3] [--chunks 5] [--out FILE]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import statistics
import subprocess
import sys
import time
from typing import Any

from std3_jax.provenance import machine_info
from std3_jax.variants import VARIANTS

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/copy_insertion.py`: this folder is sys.path[0]
    import _common

FLAG = "--xla_cpu_copy_insertion_use_region_analysis"
SETTINGS = {"default": f"{FLAG}=false", "region_analysis": f"{FLAG}=true"}


def buffer_copies(hlo_text: str, buffer_size: int) -> int:
    """Copy instructions of buffer-sized arrays ([buffer_size, …] or [runs, buffer_size, …])."""
    pattern = re.compile(rf"= f32\[(\d+,)?{buffer_size}[\],].*\bcopy\(")
    return sum(1 for line in hlo_text.splitlines() if pattern.search(line))


def worker(variant: str, seeds: int, chunks: int) -> dict[str, Any]:
    """In this process: compile, count, time and hash one vmapped `train_chunk`."""
    _common.setup_process(host_devices=1, compilation_cache=False)
    import jax
    import numpy as np

    from std3_jax import trainer

    config = _common.for_variant(_common.peers_setup(total_steps=21_000), variant)
    setup = trainer.make_setup(config)
    keys, hparams = _common.run_inputs(config, variant, seeds)
    init = jax.jit(jax.vmap(lambda k, h: trainer.init(setup, k, h)))
    state = jax.block_until_ready(init(keys, hparams))
    chunk = jax.jit(jax.vmap(lambda s: trainer.train_chunk(setup, s)[0]), donate_argnums=0)
    start = time.perf_counter()
    compiled = chunk.lower(state).compile()
    compile_s = time.perf_counter() - start
    copies = buffer_copies(compiled.as_text(), config.buffer_size)
    state = jax.block_until_ready(compiled(state))
    times = []
    for _ in range(chunks):
        start = time.perf_counter()
        state = jax.block_until_ready(compiled(state))
        times.append(time.perf_counter() - start)
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(state):
        digest.update(np.asarray(leaf).tobytes())
    median = statistics.median(times)
    return {
        "compile_s": round(compile_s, 2),
        "buffer_copies": copies,
        "chunk_s_median": round(median, 3),
        "chunk_s": [round(t, 3) for t in times],
        "env_steps_per_s": round(seeds * config.eval_every / median, 1),
        "state_sha256": digest.hexdigest()[:16],
    }


def measure(setting: str, variant: str, seeds: int, chunks: int) -> dict[str, Any]:
    """One fresh worker process with `setting`'s XLA_FLAGS."""
    env = _common.subprocess_env(PYTHONPATH=_common.REPO, XLA_FLAGS=SETTINGS[setting])
    command = [sys.executable, "-m", "benchmarks.copy_insertion", "--worker"]
    command += ["--variants", variant, "--seeds", str(seeds), "--chunks", str(chunks)]
    result = subprocess.run(command, capture_output=True, text=True, env=env, cwd=_common.REPO)
    if result.returncode != 0:
        raise RuntimeError(f"{setting}: the worker failed:\n{result.stderr[-2000:]}")
    row = json.loads(result.stdout.strip().splitlines()[-1])
    return {"setting": setting, "variant": variant, "seeds": seeds, **row}


def compare(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Paired default / region-analysis time ratios and state equality of one variant and
    size (rows in turn: default, region_analysis, default, …)."""
    by = {name: [r for r in rows if r["setting"] == name] for name in SETTINGS}
    ratios = [
        a["chunk_s_median"] / b["chunk_s_median"]
        for a, b in zip(by["default"], by["region_analysis"], strict=True)
    ]
    return {
        "variant": rows[0]["variant"],
        "seeds": rows[0]["seeds"],
        "speedup_median": round(statistics.median(ratios), 3),
        "speedups": [round(r, 3) for r in ratios],
        "identical_state": len({r["state_sha256"] for r in rows}) == 1,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--variants", default="td3,std3_c_fix")
    parser.add_argument("--seeds", default="1,4", help="comma-separated run-set sizes")
    parser.add_argument("--rounds", type=int, default=3, help="processes of each setting")
    parser.add_argument("--chunks", type=int, default=5, help="timed chunks per process")
    parser.add_argument("--out", default=None, help="also write the JSON here")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.rounds < 1 or args.chunks < 1:
        parser.error("--rounds and --chunks must be >= 1")
    variants = _common.choose_names(parser, args.variants, list(VARIANTS), "--variants")
    seed_counts = _common.choose_counts(parser, args.seeds, "--seeds")
    if args.worker:
        print(json.dumps(worker(variants[0], seed_counts[0], args.chunks)))
        return
    rows: list[dict[str, Any]] = []
    comparisons = []
    for variant in variants:
        for seeds in seed_counts:
            mine = []
            for _ in range(args.rounds):
                for setting in SETTINGS:
                    row = measure(setting, variant, seeds, args.chunks)
                    print(json.dumps(row), file=sys.stderr, flush=True)
                    mine.append(row)
            rows += mine
            comparisons.append(compare(mine))
    report = {
        "benchmark": "copy_insertion",
        "settings": SETTINGS,
        "machine": machine_info(),
        "comparisons": comparisons,
        "rows": rows,
    }
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
