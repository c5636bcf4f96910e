"""Smoothed SAC beside SAC, with Table 2's protocol: `sac`, `ssac_c_lin` and `ssac_s_lin` × 3
seeds on pendulum and the swing-up, at the classic rows' CPU budgets.

    nohup python -m benchmarks.paper_sac --commit > sac.log 2>&1 &
    python -m benchmarks.paper_sac --resume --commit     # go on after an interruption
    python -m benchmarks.paper_sac --table-only          # recompute the table from results/

Each env is one piece (one compiled program, `experiment.run`) in `--work/ENV`, trained with
the config of Table 2's CPU row of that env (`paper_table2.SCALES["cpu"]`: its preset and
changes, so the budget, the evaluations and the thresholds are the TD3 row's) with the SAC
variants' defaults (`variants.with_default_switches`: an actor and α update per env step).
When a piece finishes its raw `metrics.csv`, `config.json`, `summary.json` and a
`timing.json` are copied to `--results/cpu/sac/ENV/`, and `results/sac.md|.json` are
rewritten from every result there: per env and variant, the return and ρ̃ under Table 2's
protocol (`summary.summarize`: the 5 best evaluations by R̃ in the last 20 % of each seed,
pooled), with their % change relative to SAC's mean, and beside them the same change of the
TD3 variant on the same regulariser and schedule in Table 2's row (`results/table2.json`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from typing import Any

from std3_jax import summary
from std3_jax.rundir import write_atomic

if __package__:
    from benchmarks import _common, _pieces, paper_table2
else:  # `python benchmarks/paper_sac.py`: this folder is sys.path[0]
    import _common
    import _pieces
    import paper_table2

ENVS = ("pendulum", "inverted_pendulum_swingup")
VARIANTS = ("sac", "ssac_c_lin", "ssac_s_lin")
SEEDS = 3
TD3_OF = {"ssac_c_lin": "std3_c_lin", "ssac_s_lin": "std3_s_lin"}  # the same term on TD3


def env_config(env: str, assignments: Sequence[str] = ()) -> Any:
    """Table 2's CPU config of `env` with the SAC variants' defaults."""
    plan = paper_table2.SCALES["cpu"][env]
    return _common.build_config(
        env, assignments, preset=plan.preset, changes=plan.changes, variants=",".join(VARIANTS)
    )


def results_dir(root: str, env: str) -> str:
    return os.path.join(root, "cpu", "sac", env)


def env_summary(directory: str) -> dict[str, Any] | None:
    """`summary.summarize` of one env's committed metrics.csv (None: not trained yet)."""
    if not os.path.exists(os.path.join(directory, "metrics.csv")):
        return None
    from std3_jax.rundir import RunDir

    run_dir = RunDir(directory)
    spec = run_dir.read_spec()
    best, last = summary.default_protocol(spec.config.env)
    return summary.summarize(
        run_dir.read_metrics(),
        spec.variant_names,
        list(spec.seeds),
        spec.config.total_steps,
        best=best,
        last_fraction=last,
    )


def td3_changes(results_root: str) -> dict[str, dict[str, dict[str, list[float]]]]:
    """Table 2's cells per env: metric (performance R̃, roughness ρ̃) → TD3 variant →
    [% change of TD3's mean, std in % of TD3's mean]."""
    path = os.path.join(results_root, "table2.json")
    if not os.path.exists(path):
        return {}
    with open(path) as f:
        report = json.load(f)
    return {env: row.get("relative", {}) for env, row in report.get("envs", {}).items()}


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{value:+.1f} %"


def build_table(results_root: str) -> tuple[str, dict[str, Any]]:
    """results/sac.md and its JSON from every env's committed results."""
    td3 = td3_changes(results_root)
    report: dict[str, Any] = {"variants": list(VARIANTS), "seeds": SEEDS, "envs": {}}
    lines = [
        "# Smoothed SAC at CPU scale",
        "",
        "Per variant: the return and ρ̃ of Table 2's protocol (per seed the 5 best evaluations",
        "by R̃ in the last 20 % of training, pooled over seeds, mean ± std), and each mean's",
        "% change relative to SAC's; last columns: the same term's change on TD3 in Table 2.",
        "Written by `python -m benchmarks.paper_sac` from `results/cpu/sac/ENV/`.",
        "",
    ]
    for env in ENVS:
        stats = env_summary(results_dir(results_root, env))
        if stats is None:
            lines += [f"## {env}", "", "not trained yet", ""]
            continue
        with open(os.path.join(results_dir(results_root, env), "timing.json")) as f:
            timing = json.load(f)
        report["envs"][env] = {"summary": stats, "timing": timing}
        total = stats["protocol"]["total_steps"]
        lines += [
            f"## {env}",
            "",
            f"{total:,} steps × {SEEDS} seeds, {timing['wall_s'] / 60:.0f} min on "
            f"{timing['machine'].get('processor', '?')}.",
            "",
            "| variant | return | Δ return | ρ̃ | Δ ρ̃ | TD3's Δ R̃ | TD3's Δ ρ̃ |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, s in stats["variants"].items():
            cells = td3.get(env, {})
            perf = cells.get("performance", {}).get(TD3_OF.get(name, ""))
            rough = cells.get("roughness", {}).get(TD3_OF.get(name, ""))
            lines.append(
                f"| {name} | {s['return_mean']:.1f} ± {s['return_std']:.1f} "
                f"| {_pct(s.get('return_change_pct'))} "
                f"| {s['roughness_mean']:.4f} ± {s['roughness_std']:.4f} "
                f"| {_pct(s.get('roughness_change_pct'))} "
                f"| {_pct(perf[0] if perf else None)} | {_pct(rough[0] if rough else None)} |"
            )
        lines.append("")
    return "\n".join(lines), report


def write_table(results_root: str) -> list[str]:
    text, report = build_table(results_root)
    md, js = os.path.join(results_root, "sac.md"), os.path.join(results_root, "sac.json")
    write_atomic(md, text)
    write_atomic(js, json.dumps(report, indent=2, default=float) + "\n")
    return [md, js]


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default=",".join(ENVS), help="comma-separated envs")
    parser.add_argument("--work", default="runs/sac", help="run directories (default runs/sac)")
    parser.add_argument("--results", default="results", help="where raw results and the table go")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--resume", action="store_true", help="go on with unfinished pieces")
    parser.add_argument("--overwrite", action="store_true")
    parser.add_argument("--commit", action="store_true", help="git-commit each finished piece")
    parser.add_argument("--table-only", action="store_true")
    args = parser.parse_args(argv)
    envs = _common.choose_names(parser, args.envs, list(ENVS), "--envs")
    if not args.table_only:
        _common.setup_process()
        command = _pieces.command_line("benchmarks.paper_sac", argv)
        for env in envs:
            try:
                config = env_config(env, args.set)
            except Exception as err:  # noqa: BLE001 - a bad --set is one line
                sys.exit(f"error: {err}")
            dest = results_dir(args.results, env)
            work = os.path.join(args.work, env)
            _pieces.run_piece(
                config, VARIANTS, SEEDS, work, dest, command,
                resume=args.resume, overwrite=args.overwrite,
            )  # fmt: skip
            written = write_table(args.results)
            if args.commit:
                paths = [os.path.join(dest, n) for n in (*_pieces.RAW_FILES, "timing.json")]
                _pieces.git_commit([*paths, *written], f"results: smoothed SAC on {env}")
    for path in write_table(args.results):
        print(path)


if __name__ == "__main__":
    main()
