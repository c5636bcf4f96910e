"""std3-jax beside its peers, in one run on one machine: rejax, sbx and Stable-Baselines3.

The setup (issue "Performance and scale"): Pendulum, 400×300 networks, batch 100, buffer
2e5, 1 000 random warm-up steps, no normalisation, 21 000 env steps per run, each run a
fresh process. The peers run in their own venv, `benchmarks/.venv-peers`, which this script
creates from `benchmarks/requirements-peers.txt` if it is missing (torch first, so that pip
picks its CPU build). Ours runs through the CLI (`single_run.measure`: td3 and
std3_c_fix). Printed per row: the wall time (`wall_s`: ours, the whole CLI process; a peer,
its training with its compile, from its agent's creation), the whole process's wall time
for every row (`process_wall_s`, interpreter start and imports included, timed by this
script), the steady env-steps/s, and each run's final return, so that nobody compares a
run that does not learn; then our ratio to each peer in each of the three (`wall`,
`process_wall`, `steady`), and the scaling of vmapped seeds (1, 2, 4, 8) for us and for
rejax. Reports from before 2026-12-21 have no `process_wall_s`.

    python -m benchmarks.peers [--seeds 1,2,4,8] [--repeats 1] [--scaling-repeats 1]
        [--sb3-threads 1,C] [--out benchmarks/results/peers/NAME.json]
    python -m benchmarks.peers --pool A.json B.json ...

`--pool` measures nothing: it reads earlier reports and takes every repeat of every report
that has all five 1-seed rows as one pass, then gives each pass's paired ratios and their
medians over all passes, with STD3_C,fix's steady rate relative to TD3's in the same pass.
It refuses reports measured on different machines (`machine_info`'s CPU and core count).

SB3 trains once per torch thread count in `--sb3-threads`, in turn with the other rows and
paired with ours as every peer is. The default, `1,C` for C cores, gives the row "sb3"
(one thread, SB3's only row before 2026-12-23) and "sb3 C threads", torch's own
default, which is what SB3's users get: on the 2-core box it trained 1.03–1.31× faster than
one thread over fourteen repeats (docs/performance.md).

`--repeats N` runs the five 1-seed rows N times in turn (rejax, sbx, SB3, ours, ours, then
again), so that a drift of a shared machine hits every row alike; the ratios are then the
medians of the N paired ratios (each repeat's ratios are kept too). `--scaling-repeats M`
does the same for the scaling rows (rejax and ours at each seed count, M times in turn).

On a GPU, `--peers-jax-extra cuda12` also installs jax[cuda12] in the peers' venv (at its
own jax version), so that rejax and sbx run on the GPU as ours does; SB3 stays on CPU torch.

With `--out`, the report is rewritten after every row, so an interrupted run keeps what it
measured (`"complete": false` until the last row).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable
from typing import Any

from std3_jax.provenance import machine_info

if __package__:
    from benchmarks import _common, single_run
else:  # `python benchmarks/peers.py`: this folder is sys.path[0]
    import _common
    import single_run

HERE = os.path.dirname(os.path.abspath(__file__))
PEERS_VENV = os.path.join(HERE, ".venv-peers")
PEERS_PYTHON = os.path.join(PEERS_VENV, "bin", "python")
PEER_WORKER = os.path.join(HERE, "_peer_worker.py")


PEERS = ("rejax", "sbx", "sb3")
OUR_VARIANTS = ("td3", "std3_c_fix")


def our_row(variant: str) -> str:
    """The name of our row for `variant`."""
    return f"std3-jax {variant}"


OURS_TD3 = our_row("td3")  # the row every ratio is of
OUR_ROWS = tuple(map(our_row, OUR_VARIANTS))
ONE_SEED_ROWS = (*PEERS, *OUR_ROWS)  # what a pass needs to be pooled
ROW_FIELDS = {"peer", "seeds", "wall_s", "steady_env_steps_per_s"}  # what `paired` reads


def peer_rows(names: Iterable[str]) -> list[str]:
    """The peers' row names among `names`, once each, in order (SB3's at each thread count)."""
    return [n for n in dict.fromkeys(names) if n not in OUR_ROWS]


def ensure_peers_venv(jax_extra: str | None = None) -> None:
    """Create benchmarks/.venv-peers with the pinned peers if it does not exist. With
    `jax_extra` (e.g. "cuda12"), also install `jax[jax_extra]` at the venv's own jax
    version, so that rejax and sbx run on the accelerator as ours does."""
    pip = [PEERS_PYTHON, "-m", "pip", "install", "-q"]
    if not os.path.exists(PEERS_PYTHON):
        subprocess.run([sys.executable, "-m", "venv", PEERS_VENV], check=True)
        subprocess.run([*pip, "torch==2.13.0"], check=True)
        subprocess.run([*pip, "-r", os.path.join(HERE, "requirements-peers.txt")], check=True)
    if jax_extra:
        version = subprocess.run(
            [PEERS_PYTHON, "-c", "import jax; print(jax.__version__)"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        subprocess.run([*pip, f"jax[{jax_extra}]=={version}"], check=True)


def default_sb3_threads() -> str:
    """`--sb3-threads`'s default: one thread, then torch's default of one per core."""
    return ",".join(map(str, dict.fromkeys((1, os.cpu_count() or 1))))


def sb3_row(torch_threads: int) -> str:
    """The name of SB3's row with `torch_threads` intra-op threads: "sb3" for one, the
    row every earlier report has."""
    return "sb3" if torch_threads == 1 else f"sb3 {torch_threads} threads"


def peer(
    name: str,
    seeds: int,
    total_steps: int,
    *,
    torch_threads: int | None = None,
    seed: int | None = None,
) -> dict[str, Any]:
    """One peer run in a fresh process of the peers' venv: the worker's row (`wall_s` from
    its agent's creation to the end of training) and `process_wall_s`, the whole process
    (interpreter start and imports included), timed from here as ours is. The worker's
    temporary files (SB3's logger makes a folder per run) go to a folder removed after it.
    `torch_threads` (SB3 only) names the row `sb3_row(torch_threads)`; `seed` is the
    worker's `--seed` (its `sbx_sac` mode, `peers_sac.py`'s)."""
    if torch_threads is not None and name != "sb3":
        raise ValueError(f"torch_threads is SB3's, not {name}'s")
    command = [PEERS_PYTHON, PEER_WORKER, name, "--seeds", str(seeds)]
    if torch_threads is not None:
        command += ["--torch-threads", str(torch_threads)]
    if seed is not None:
        command += ["--seed", str(seed)]
    with tempfile.TemporaryDirectory(prefix="std3_jax_peer_") as tmp:
        env = _common.subprocess_env(TMPDIR=tmp)
        start = time.perf_counter()
        result = subprocess.run(
            [*command, "--total-steps", str(total_steps)], capture_output=True, text=True, env=env
        )
        process_wall_s = time.perf_counter() - start
    if result.returncode != 0:
        raise RuntimeError(f"{name} failed:\n{result.stderr[-3000:]}")
    row = json.loads(result.stdout.strip().splitlines()[-1])
    if torch_threads is not None:
        row["peer"] = sb3_row(torch_threads)
    return {**row, "process_wall_s": round(process_wall_s, 1)}


def ours(variant: str, seeds: int, total_steps: int) -> dict[str, Any]:
    """Our CLI, default layout, with the same setup."""
    row = single_run.measure("default", variant, seeds, total_steps, 5_000)
    return {
        "peer": our_row(variant),
        "seeds": seeds,
        "wall_s": row["process_wall_s"],
        "process_wall_s": row["process_wall_s"],
        "compile_s": row["compile_s"],
        "steady_env_steps_per_s": row["env_steps_per_s"],
        "final_return": row["final_return"],
    }


def paired(ours_row: dict[str, Any], peer_row: dict[str, Any]) -> dict[str, float]:
    """Ours over a peer measured in the same pass, > 1 meaning ours is faster: `wall`
    (theirs / ours: our whole process against the peer's training with its compile),
    `steady` (env-steps/s, ours / theirs) and, where both rows have it, `process_wall`
    (theirs / ours, both whole processes)."""
    ratios = {
        "wall": peer_row["wall_s"] / ours_row["wall_s"],
        "steady": ours_row["steady_env_steps_per_s"] / peer_row["steady_env_steps_per_s"],
    }
    if "process_wall_s" in peer_row and "process_wall_s" in ours_row:
        ratios["process_wall"] = peer_row["process_wall_s"] / ours_row["process_wall_s"]
    return ratios


def summarize(pairs: list[dict[str, float]]) -> dict[str, Any]:
    """`paired` ratios of several passes: per measure, their median, each pass's, and the
    95 % bootstrap interval of the median (None for one pass). A measure that only newer
    reports have (`process_wall`) is taken over the passes that have it, as `pool` does."""
    measures = [m for m in ("steady", "wall", "process_wall") if any(m in p for p in pairs)]
    values = {m: [p[m] for p in pairs if m in p] for m in measures}
    return {
        **{m: round(statistics.median(v), 2) for m, v in values.items()},
        **{f"{m}_per_repeat": [round(x, 2) for x in v] for m, v in values.items()},
        **{f"{m}_ci95": _common.median_interval(v, digits=2) for m, v in values.items()},
    }


def ratios(rows: list[dict[str, Any]], repeats: int) -> dict[str, dict[str, Any]]:
    """Our td3 over each peer's row (SB3's at each thread count), per repeat and the median
    over the repeats: steady env-steps/s (ours / theirs) and wall time (theirs / ours), so
    > 1 means ours is faster."""
    by = {(r["peer"], r.get("repeat", 0)): r for r in rows}
    names = peer_rows(r["peer"] for r in rows)
    return {
        f"{OURS_TD3} / {name}": summarize(
            [paired(by[(OURS_TD3, k)], by[(name, k)]) for k in range(repeats)]
        )
        for name in names
    }


def scaling_pairs(scaling_rows: list[dict[str, Any]]) -> dict[int, list[dict[str, float]]]:
    """Seeds -> `paired` ratios of our td3 over rejax, one per repeat that has both
    rows at that many seeds, in repeat order (a row without "repeat" is repeat 0)."""
    by = {(r["peer"], r["seeds"], r.get("repeat", 0)): r for r in scaling_rows}
    pairs: dict[int, list[dict[str, float]]] = {}
    for seeds, k in sorted({(seeds, k) for _, seeds, k in by}):
        if ("rejax", seeds, k) in by and (OURS_TD3, seeds, k) in by:
            pair = paired(by[(OURS_TD3, seeds, k)], by[("rejax", seeds, k)])
            pairs.setdefault(seeds, []).append(pair)
    return pairs


def scaling_ratios(scaling_rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Our td3 over rejax at each vmapped seed count (> 1: ours is faster), per repeat and
    the median over the repeats."""
    return {f"{seeds} seeds": summarize(p) for seeds, p in scaling_pairs(scaling_rows).items()}


def pool(reports: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Every complete repeat of the 1-seed rows in `reports` (name -> report) as one pass:
    per pass, our td3's `paired` ratios to each peer row it has (SB3's at each thread
    count among them; > 1: ours is faster) and
    STD3_C,fix's steady rate over TD3's; then the median of each over the passes, with its
    95 % bootstrap interval. The scaling rows pool the same way: every repeat with both
    rejax's and our td3's row at a seed count is one pass of that count. A ValueError if a
    report is malformed, the reports' machines differ, or no repeat is complete."""
    passes = []
    scaling: dict[int, list[dict[str, float]]] = {}
    for name, report in reports.items():
        rows = _common.report_rows(name, report, "rows", ROW_FIELDS, "peers")
        if "seed_scaling" in report:
            scaling_rows = _common.report_rows(name, report, "seed_scaling", ROW_FIELDS, "peers")
            for seeds, pairs in scaling_pairs(scaling_rows).items():
                scaling.setdefault(seeds, []).extend(pairs)
        rows = [r for r in rows if r["seeds"] == 1]
        for k in sorted({r.get("repeat", 0) for r in rows}):
            mine = {r["peer"]: r for r in rows if r.get("repeat", 0) == k}
            if all(p in mine for p in ONE_SEED_ROWS):
                passes.append((name, k, mine))
    if not passes:
        raise ValueError("no report has a complete repeat of the five 1-seed rows")
    machine = _common.common_machine(reports)
    xla_cpu_flags = _common.common_xla_cpu_flags(reports)
    per_pass = []
    for name, k, mine in passes:
        td3 = mine[OURS_TD3]
        entry: dict[str, Any] = {"report": name, "repeat": k, "td3_wall_s": td3["wall_s"]}
        for peer_name in peer_rows(mine):
            for measure, ratio in paired(td3, mine[peer_name]).items():
                entry[f"{measure}_vs_{peer_name}"] = round(ratio, 2)
        c_fix = mine[our_row("std3_c_fix")]["steady_env_steps_per_s"]
        entry["c_fix_steady_over_td3"] = round(c_fix / td3["steady_env_steps_per_s"], 3)
        per_pass.append(entry)
    # A measure that only newer reports have (process_wall) pools over the passes with it.
    keys = list(dict.fromkeys(k for p in per_pass for k in p if k not in ("report", "repeat")))
    values = {k: [p[k] for p in per_pass if k in p] for k in keys}
    medians = {k: round(statistics.median(v), 3) for k, v in values.items()}
    intervals = {k: _common.median_interval(v, digits=3) for k, v in values.items()}
    return {
        "benchmark": "peers_pool",
        "machine": machine,
        "xla_cpu_flags": xla_cpu_flags,
        "passes": per_pass,
        "medians": medians,
        "medians_ci95": intervals,
        "scaling_vs_rejax": {f"{n} seeds": summarize(p) for n, p in sorted(scaling.items())},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--total-steps", type=int, default=21_000)
    parser.add_argument("--seeds", default="1,2,4,8", help="vmapped seeds for the scaling rows")
    parser.add_argument("--repeats", type=int, default=1, help="rounds of the 1-seed rows")
    parser.add_argument("--scaling-repeats", type=int, default=1, help="rounds of the scaling rows")
    parser.add_argument("--out", default=None)
    parser.add_argument(
        "--peers-jax-extra",
        default=None,
        metavar="EXTRA",
        help="also install jax[EXTRA] in the peers' venv, e.g. cuda12 on an NVIDIA GPU",
    )
    parser.add_argument(
        "--sb3-threads",
        default=default_sb3_threads(),
        metavar="N[,N...]",
        help="SB3's torch threads, a row per count (default: 1 and one per core)",
    )
    parser.add_argument(
        "--pool", nargs="+", metavar="REPORT", help="pool earlier reports; measure nothing"
    )
    args = parser.parse_args()
    if args.pool:
        reports = _common.read_reports(parser, args.pool)
        try:
            _common.emit_json(pool(reports), args.out)
        except ValueError as err:
            parser.error(f"--pool: {err}")
        return
    seed_counts = _common.choose_counts(parser, args.seeds, "--seeds")
    sb3_threads = _common.choose_counts(parser, args.sb3_threads, "--sb3-threads")
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.scaling_repeats < 1:
        parser.error(f"--scaling-repeats must be >= 1, got {args.scaling_repeats}")
    extra = args.peers_jax_extra
    if extra is not None and not re.fullmatch(r"[a-z0-9_-]+(,[a-z0-9_-]+)*", extra):
        parser.error(f"--peers-jax-extra must be pip extras such as cuda12, got {extra!r}")
    ensure_peers_venv(extra)
    steps = args.total_steps
    report: dict[str, Any] = {
        "benchmark": "peers",
        "total_steps": steps,
        "sb3_torch_threads": sb3_threads,
        "machine": machine_info(),
        "xla_cpu_flags": _common.our_xla_cpu_flags(),
        "rows": [],
        "ratios_ours_over_peer": {},
        "seed_scaling": [],
        "complete": False,
    }

    def add(part: str, row: dict[str, Any]) -> None:
        """Keep a measured row: printed, and in --out at once (an interrupt keeps it)."""
        print(json.dumps(row), file=sys.stderr, flush=True)
        report[part].append(row)
        if args.out:
            _common.write_json(report, args.out)

    for repeat in range(args.repeats):
        for name in PEERS:
            for threads in sb3_threads if name == "sb3" else [None]:
                add("rows", {**peer(name, 1, steps, torch_threads=threads), "repeat": repeat})
        for variant in OUR_VARIANTS:
            add("rows", {**ours(variant, 1, steps), "repeat": repeat})
    report["ratios_ours_over_peer"] = ratios(report["rows"], args.repeats)
    for repeat in range(args.scaling_repeats):
        for seeds in seed_counts:
            if seeds == 1:
                continue
            add("seed_scaling", {**peer("rejax", seeds, steps), "repeat": repeat})
            add("seed_scaling", {**ours("td3", seeds, steps), "repeat": repeat})
    report["scaling_ratios"] = scaling_ratios(report["seed_scaling"])
    report["complete"] = True
    _common.emit_json(report, args.out)


if __name__ == "__main__":
    main()
