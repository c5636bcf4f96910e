"""What writing each chunk's checkpoint in the background saves a CLI run.

`CheckpointStore.save` hands the state to orbax and returns while orbax writes it, so the
next chunk trains meanwhile. This benchmark compares that with a store that waits after
each `save` until the checkpoint is on disk (as the store did before), inside one run:

- `background`: the store as it is;
- `waiting`: `save` followed by `CheckpointStore.wait`: the device idles meanwhile.

A run (`experiment.run`, what `python -m std3_jax.train` calls) of the `--setup` switches
arm every two chunks (B B W W B B …; the next repeat starts with W). The period of a chunk
is the time from the end of its predecessor's hooks to the end of its own, so it holds
the chunk, its own `save` and whatever its predecessor's background write took from it.
Only the second chunk of each pair is compared: its predecessor ran the same arm, so its
period is that arm's whole cost per chunk. On two cores orbax's writer threads compete
with training for the CPU, so only this end-to-end period says what the overlap gains.
Neighbouring chunks pair up (B-after-B with the W-after-W two chunks later), so that a
drift of a shared machine hits both alike; the compile is cached before the first repeat.

Setups:
- `readme`: the README's first command (pendulum's quick preset, td3 and std3_c_lin, 3
  seeds): 6 runs, 30 chunks of 500 env steps, a checkpoint after each;
- `peers`: the peers' setup (`_common.peers_setup`): 1 td3 run, 400×300, buffer 2e5, 20
  chunks of 1 000 env steps (`benchmarks/peers.py` runs it with 4 chunks of 5 000, too
  few to pair).

Prints one JSON document: every chunk's period, arm and time blocked in `save`; per arm
the median period of the compared chunks (with its 95 % bootstrap interval); and the
median of the paired differences (background minus waiting; negative: faster), also as a
fraction of the waiting arm's period.

    python -m benchmarks.checkpoint_writes [--setup readme] [--repeats 2] [--out FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator
from typing import Any

from std3_jax import experiment
from std3_jax.config import TrainConfig
from std3_jax.host_loop import RoundReport
from std3_jax.provenance import machine_info
from std3_jax.rundir import CheckpointStore

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/checkpoint_writes.py`: this folder is sys.path[0]
    import _common

ARMS = ("background", "waiting")
SETUPS = ("readme", "peers")


def setup(name: str) -> tuple[TrainConfig, str, int]:
    """(config, variants, seeds) of a setup (see the module docstring)."""
    if name == "readme":
        variants = "td3,std3_c_lin"
        return _common.build_config("pendulum", variants=variants), variants, 3
    config = _common.for_variant(_common.peers_setup(total_steps=21_000), "td3")
    return config, "td3", 1


def arm_of(chunk: int, repeat: int) -> str:
    """The arm of a chunk (1-based): two chunks each in turn, the first arm by repeat."""
    return ARMS[((chunk - 1) // 2 + repeat) % 2]


@contextlib.contextmanager
def timed_saves(arm: Callable[[int], str], blocked_s: dict[int, float]) -> Iterator[None]:
    """Inside: each `CheckpointStore.save` of a chunk timed into `blocked_s[chunk]`, and
    followed by `wait` where `arm(chunk) == "waiting"` (on disk before the next chunk)."""
    original = CheckpointStore.save

    def save(self: CheckpointStore, chunk: int, state: Any, fingerprint: str) -> None:
        start = time.perf_counter()
        original(self, chunk, state, fingerprint)
        if arm(chunk) == "waiting":
            self.wait()
        blocked_s[chunk] = time.perf_counter() - start

    CheckpointStore.save = save  # type: ignore[method-assign]
    try:
        yield
    finally:
        CheckpointStore.save = original  # type: ignore[method-assign]


def measure(config: TrainConfig, variants: str, seeds: int, repeat: int) -> list[dict]:
    """One run of every chunk, the arms switching every two chunks: a row per chunk."""
    ends: dict[int, float] = {}
    blocked_s: dict[int, float] = {}

    def mark(report: RoundReport) -> None:  # after the built-in hooks, the save included
        ends[report.chunk] = time.perf_counter()

    with tempfile.TemporaryDirectory() as out, timed_saves(lambda c: arm_of(c, repeat), blocked_s):
        experiment.run(
            config, variants, seeds, out, progress=False, make_plots=False,
            max_chunks=config.num_chunks, hooks=[mark],
        )  # fmt: skip
    return [
        {
            "repeat": repeat,
            "chunk": chunk,
            "arm": arm_of(chunk, repeat),
            "previous_arm": arm_of(chunk - 1, repeat),
            "period_s": round(ends[chunk] - ends[chunk - 1], 4),
            "save_blocked_s": round(blocked_s[chunk], 4),
        }
        for chunk in sorted(ends)
        if chunk - 1 in ends
    ]


def summarize(rows: list[dict]) -> dict[str, Any]:
    """Per arm the median period of the chunks whose predecessor ran the same arm, and the
    paired differences: each such background chunk with the waiting one two chunks away in
    the same repeat (after it, else before it)."""
    same = {(r["repeat"], r["chunk"]): r for r in rows if r["arm"] == r["previous_arm"]}
    arms = {}
    for arm in ARMS:
        periods = [r["period_s"] for r in same.values() if r["arm"] == arm]
        blocked = [r["save_blocked_s"] for r in same.values() if r["arm"] == arm]
        arms[arm] = {
            "chunks": len(periods),
            "period_s": _median(periods),
            "period_interval_s": _common.median_interval(periods, 4),
            "save_blocked_s": _median(blocked),
        }
    differences, fractions = [], []
    for (repeat, chunk), row in same.items():
        if row["arm"] != "background":
            continue
        partner = same.get((repeat, chunk + 2)) or same.get((repeat, chunk - 2))
        if partner is not None:
            differences.append(row["period_s"] - partner["period_s"])
            fractions.append(differences[-1] / partner["period_s"])
    return {
        "arms": arms,
        "pairs": len(differences),
        "background_minus_waiting_s": _median(differences),
        "background_minus_waiting_interval_s": _common.median_interval(differences, 4),
        "background_minus_waiting_fraction": _median(fractions),
    }


def _median(values: list[float]) -> float | None:
    return round(statistics.median(values), 4) if values else None


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--setup", default="readme", choices=SETUPS)
    parser.add_argument("--repeats", type=int, default=2, help="whole runs (default 2)")
    parser.add_argument("--out", default=None, help="also write the JSON report here")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    config, variants, seeds = setup(args.setup)
    _common.setup_process()  # as the CLI: one host device per core, the compilation cache
    with tempfile.TemporaryDirectory() as out:  # compile once, so that no repeat pays for it
        experiment.run(config, variants, seeds, out, progress=False, make_plots=False, max_chunks=1)
    rows = []
    for repeat in range(args.repeats):
        rows += measure(config, variants, seeds, repeat)
        print(json.dumps(summarize(rows)), flush=True)
    report = {
        "benchmark": "checkpoint_writes",
        "setup": args.setup,
        "variants": variants,
        "seeds": seeds,
        "chunks": config.num_chunks,
        "eval_every": config.eval_every,
        "machine": machine_info(),
        **summarize(rows),
        "rows": rows,
    }
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
