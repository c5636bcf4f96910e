"""The paper's Table 2 (and Fig. 5) with our code: all seven variants × seeds per env.

    # CPU scale, one env at a time, in the background; commit each piece as it finishes
    nohup python -m benchmarks.paper_table2 --scale cpu --envs pendulum --commit > t2.log 2>&1 &
    # after an interruption (Ctrl-C, a crash, a closed laptop): go on where it stopped
    python -m benchmarks.paper_table2 --scale cpu --envs pendulum --resume --commit
    # one group of a split env only (the others already in --results)
    python -m benchmarks.paper_table2 --scale cpu --envs inverted_double_pendulum --groups group2
    # the tables only, recomputed from the committed metrics.csv files
    python -m benchmarks.paper_table2 --scale cpu --table-only

Per env, the seven variants × seeds train as one compiled program (`experiment.run`, the
program of `python -m std3_jax.train`), in `--work/SCALE/ENV/GROUP`. Where one program would
take longer than a working period, an env's plan splits the variants into groups, each with
TD3 and the same seeds (TD3's rows must then agree bit for bit across the groups trained on
one machine; they are checked. A group trained on another machine, whose XLA CPU code may
round differently, is compared with its own TD3, and the table says so). A plan's reruns
are groups trained last whose variants' rows replace the earlier groups' in the table (an
adaptive pair rerun with a band calibrated after the first groups ran). A plan's seed
blocks add seeds after its own (`--first-seed`'s seeds, in groups of their own, TD3 checked
within each block): the table pools them with the plan's seeds once a block holds every
variant, and until then says what it holds. When a group
finishes, its raw `metrics.csv`, `config.json` and `summary.json` are copied to
`--results/SCALE/ENV/GROUP/` with a `timing.json` (wall time, machine), and
`--results/table2[_SCALE].md|.json` are rewritten from every result there.

The table follows the paper's (sec. 5, Table 2): per seed, the B best evaluations by reward
per step R̃ in the last T_B of training (the env's default protocol), pooled over seeds;
each cell is the variant's mean performance R̃ (top) or roughness ρ̃ (bottom) as a % change
of TD3's mean, ± its std as a % of TD3's mean. Bold: the best mean of the row and every mean
within the best's std of it (the paper does not state its rule; this one gives its bold
cells in 18 of its 20 rows, a rounding tie on IDP and the Lunar row aside). "# Best":
per variant, the envs where it is bold in both; for the adaptive variants, in parentheses,
the envs where it is bold in performance. The paper's value stands beside each cell.

`--scale cpu` is sized for the 2-core CPU box (see `results/RESULTS.md`), with the adaptive
thresholds calibrated on our envs (`presets.py`); `--scale paper` is the paper's budgets
(Table 1 thresholds) for GPUs: the four envs of the CPU scale plus hopper, walker2d, ant.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from collections.abc import Mapping, Sequence
from typing import Any

from std3_jax import plots, presets, summary
from std3_jax.config import TrainConfig
from std3_jax.errors import ConfigError
from std3_jax.rundir import RunDir, write_atomic
from std3_jax.variants import VARIANTS

if __package__:
    from benchmarks import _common, _pieces
else:  # `python benchmarks/paper_table2.py`: this folder is sys.path[0]
    import _common
    import _pieces

# Table 2's seven: every TD3 variant but the reward-penalty baseline (the highway's Fig. 6).
ALL_VARIANTS: tuple[str, ...] = tuple(
    n for n, v in VARIANTS.items() if v.algorithm == "td3" and not v.reward_penalty
)
ADAPTIVE = ("std3_s_adapt", "std3_c_adapt")


@dataclasses.dataclass(frozen=True)
class Rerun:
    """A group trained after an env's groups whose variants' rows replace theirs in the
    table (TD3's stay the first group's): for a change that needs only some variants
    retrained, such as an adaptive band calibrated after the first groups ran. The replaced
    groups' raw results stay under `--results`; the table says which rows were replaced."""

    name: str
    variants: tuple[str, ...]
    changes: Mapping[str, Any]
    reason: str


@dataclasses.dataclass(frozen=True)
class SeedBlock:
    """Seeds first_seed … first_seed + seeds − 1 of an env, added after its plan's seeds in
    groups of their own (TD3 first in each; together they cover the seven variants), with
    the plan's changes. The table pools a block's rows with the plan's seeds once the block
    holds every variant; TD3's rows are checked within a block, where the seeds agree."""

    name: str
    first_seed: int
    seeds: int
    groups: tuple[tuple[str, ...], ...]
    reason: str

    def seed_range(self) -> range:
        return range(self.first_seed, self.first_seed + self.seeds)


@dataclasses.dataclass(frozen=True)
class Budget:
    """How an env's CPU budget is measured before its row trains: TD3 alone, the plan's
    seeds and changes, trained once to the largest candidate (TD3 reads no schedule, so its
    first N steps are the run at budget N). The budget is the smallest candidate at which
    TD3's median seed, by the mean of its B best evaluations in the last T_B, reaches
    `floor`; the largest when none does (`choose_budget`). `chosen` is that outcome, written
    into the plan once the piece has landed (None: not measured, and the row cannot train),
    and `td3_roughness` TD3's pooled late ρ̃ there, which calibrates the adaptive band
    (`presets.calibrated_thresholds`, sec. 5.2: ρ_M ≈ ½ TD3's ρ̃)."""

    floor: float
    candidates: tuple[int, ...] = (200_000, 300_000)
    chosen: int | None = None
    td3_roughness: float | None = None

    def __post_init__(self) -> None:
        if not self.candidates or list(self.candidates) != sorted(set(self.candidates)):
            raise ValueError(f"budget candidates must increase, got {self.candidates}")
        if self.chosen is not None and self.chosen not in self.candidates:
            raise ValueError(f"chosen budget {self.chosen} is not a candidate")
        if (self.chosen is None) != (self.td3_roughness is None):
            raise ValueError("a measured budget sets chosen and td3_roughness together")


@dataclasses.dataclass(frozen=True)
class Group:
    """One trained group of a plan: a run directory of `variants` × seeds, one program.
    `seeds` None: the plan's (or `--seeds`), from seed 0."""

    name: str
    variants: tuple[str, ...]
    changes: Mapping[str, Any]
    first_seed: int = 0
    seeds: int | None = None


def _covers_the_seven(groups: Sequence[tuple[str, ...]], td3_from_budget: bool = False) -> bool:
    covered = [v for group in groups for v in group]
    if td3_from_budget:  # the six others, once each; TD3 is the budget piece's
        return sorted(covered) == sorted(v for v in ALL_VARIANTS if v != "td3")
    return set(covered) == set(ALL_VARIANTS) and all(g[0] == "td3" for g in groups)


@dataclasses.dataclass(frozen=True)
class EnvPlan:
    """How one env of a scale is trained: preset, changes on top of it, seeds, groups,
    reruns that replace some of the groups' variants, and seed blocks that add seeds."""

    env: str
    preset: str
    seeds: int
    changes: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    groups: tuple[tuple[str, ...], ...] = (ALL_VARIANTS,)
    reruns: tuple[Rerun, ...] = ()
    seed_blocks: tuple[SeedBlock, ...] = ()
    budget: Budget | None = None
    # TD3's rows are the budget piece's (its first total_steps; TD3 reads no schedule), and
    # the groups hold the six other variants: TD3 is trained once, not once per group.
    td3_from_budget: bool = False

    def __post_init__(self) -> None:
        if self.budget is not None and "total_steps" in self.changes:
            raise ValueError(f"{self.env}: a plan with a budget takes total_steps from it")
        if self.td3_from_budget:
            if self.budget is None or self.reruns or self.seed_blocks:
                raise ValueError(
                    f"{self.env}: td3_from_budget needs a budget, and no reruns or seed blocks"
                )
            if not _covers_the_seven(self.groups, td3_from_budget=True):
                raise ValueError(
                    f"{self.env}: with td3_from_budget the groups hold the six variants other "
                    "than td3, each once"
                )
        elif not _covers_the_seven(self.groups):
            raise ValueError(f"{self.env}: groups must cover the seven variants, td3 first")
        for rerun in self.reruns:
            v = rerun.variants
            if len(v) < 2 or v[0] != "td3" or not set(v) <= set(ALL_VARIANTS):
                raise ValueError(f"{self.env}: rerun {rerun.name!r} must be td3 and variants")
        if self.reruns and self.seed_blocks:
            # A block would train the rerun's variants without the rerun's changes.
            raise ValueError(f"{self.env}: a plan with reruns cannot also add seed blocks")
        taken = set(range(self.seeds))
        for block in self.seed_blocks:
            if not _covers_the_seven(block.groups):
                raise ValueError(
                    f"{self.env}: seed block {block.name!r}'s groups must cover the seven "
                    "variants, td3 first"
                )
            if block.first_seed < 0 or block.seeds < 1 or taken & set(block.seed_range()):
                raise ValueError(
                    f"{self.env}: seed block {block.name!r} must add new seeds (seeds "
                    f"{block.first_seed}..{block.first_seed + block.seeds - 1} overlap "
                    f"{sorted(taken)} or are empty)"
                )
            taken |= set(block.seed_range())
        names = self.group_names()
        if len(set(names)) != len(names):
            raise ValueError(f"{self.env}: group names must differ: {', '.join(names)}")

    def group_names(self) -> list[str]:
        """Every group's name, in the order they are trained."""
        return [group.name for group in self.trained_groups()]

    def row_changes(self) -> dict[str, Any]:
        """The changes every group of the row trains with: the plan's, and the measured
        budget's total_steps (a `ConfigError` while it is not measured)."""
        if self.budget is None:
            return dict(self.changes)
        if self.budget.chosen is None:
            raise ConfigError(
                f"{self.env}'s budget is not measured yet: train TD3 first with "
                f"`python -m benchmarks.paper_table2 --envs {self.env} --budget`, then set "
                "the plan's Budget.chosen to what it reports"
            )
        band = presets.calibrated_thresholds(self.budget.td3_roughness)
        return {
            **self.changes,
            "total_steps": self.budget.chosen,
            **dict(zip(("rho_min", "rho_max"), band)),
        }

    def budget_changes(self) -> dict[str, Any]:
        """The changes of the budget piece: the row's, at the largest candidate."""
        assert self.budget is not None
        return {**self.changes, "total_steps": self.budget.candidates[-1]}

    def trained_groups(self) -> list[Group]:
        """Every group in training order: the groups, the reruns, then the seed blocks'."""
        if self.td3_from_budget:  # named by their variants: std3_s_fix, …
            base = ["_and_".join(v.removeprefix("std3_") for v in g) for g in self.groups]
            base = [f"std3_{name}" if len(g) == 1 else name for name, g in zip(base, self.groups)]
        elif len(self.groups) == 1:
            base = ["all"]
        else:
            base = [f"group{i + 1}" for i in range(len(self.groups))]
        # Until the budget is measured the groups have names but no budget; `main` asks
        # `row_changes` first, which refuses to train them.
        measured = self.budget is None or self.budget.chosen is not None
        changes = self.row_changes() if measured else dict(self.changes)
        trained = [Group(n, g, changes) for n, g in zip(base, self.groups)]
        trained += [Group(r.name, r.variants, {**changes, **r.changes}) for r in self.reruns]
        for block in self.seed_blocks:
            trained += [
                Group(f"{block.name}_group{i + 1}", g, changes, block.first_seed, block.seeds)
                for i, g in enumerate(block.groups)
            ]
        return trained


# Two groups of four (TD3 in both): each about half the env's wall time.
_SPLIT = (
    ("td3", "std3_s_fix", "std3_s_lin", "std3_c_fix"),
    ("td3", "std3_c_lin", "std3_s_adapt", "std3_c_adapt"),
)

# Three groups of three (TD3 in each), for an env whose groups of four take too long.
_SPLIT3 = (
    ("td3", "std3_s_fix", "std3_s_lin"),
    ("td3", "std3_c_fix", "std3_c_lin"),
    ("td3", "std3_s_adapt", "std3_c_adapt"),
)

# One variant per group and TD3 from the budget piece (`EnvPlan.td3_from_budget`): on the
# 2-core box a locomotion group of 3 seeds takes about 2 h (the budget piece's 122 min for
# hopper), so each piece fits a working period and TD3 is not retrained beside every group.
_ONE_EACH = tuple((v,) for v in ALL_VARIANTS if v != "td3")

# TD3's return the budget must reach on each locomotion env (`Budget.floor`): a policy that
# hops, walks or runs, not one that stands.
LOCOMOTION_FLOORS = {"hopper": 1000.0, "walker2d": 800.0, "ant": 800.0}
# The budget pieces' outcomes (results/cpu/budget/ENV/budget.json): the chosen steps and
# TD3's pooled late ρ̃ there. Hopper's median seed reaches 919 at 200 000 steps and 880 at
# 300 000, under its floor of 1 000 at both, so its row trains at the larger candidate;
# walker2d's reaches 708 at 200 000 (under 800) and 1 724 at 300 000.
LOCOMOTION_BUDGETS: dict[str, tuple[int, float]] = {
    "hopper": (300_000, 0.4306792060534159),
    "walker2d": (300_000, 0.30310642421245576),
}

# Sec. 5.2's rule applied to TD3's pooled ρ̃ at the pendulum table's own 100 000 steps,
# 0.117 ± 0.150 (5 seeds, results/investigations/pendulum_100k_td3_s_lin, AMD EPYC; group1's
# TD3 is the same five runs, checked against it when it lands).
PENDULUM_TD3_ROUGHNESS = 0.117
_PENDULUM_BAND = presets.calibrated_thresholds(PENDULUM_TD3_ROUGHNESS)  # (0.053, 0.059)

SCALES: dict[str, dict[str, EnvPlan]] = {
    "cpu": {
        plan.env: plan
        for plan in (
            # The paper's 100 000 steps: at 50 000 (results/investigations/pendulum_50k_table)
            # S,lin's λ ramps over only 20 000 steps and it loses 15 % of TD3's return
            # (results/RESULTS.md, "The supervised variants"). Two groups of four, about
            # 2 h each on the 2-core box.
            EnvPlan(
                "pendulum",
                "quick",
                seeds=5,
                changes={
                    "total_steps": 100_000,
                    **dict(zip(("rho_min", "rho_max"), _PENDULUM_BAND)),
                },
                groups=_SPLIT,
            ),
            # An evaluation every 1 000 steps, not the quick preset's 5 000: the last 20 % then
            # holds 20 per seed and B = 5 picks the best quarter of them, the paper's ratio at
            # its 500 000 steps with k_e = 5 000 (at 5 000 it holds 5 and selects nothing), and
            # λ_k of the adaptive variants gets 95 updates, not 19: results/RESULTS.md and
            # results/investigations/swingup_eval_every_5000 (the table's first run).
            # Seeds 3-5 were added in three groups (trained with `--first-seed 3`, the
            # table's config field for field) to tell C,fix's stuck seed and the misses of
            # S,fix and C,lin on seeds 0-2 from one 3-seed sample: results/RESULTS.md.
            EnvPlan(
                "inverted_pendulum_swingup",
                "quick",
                seeds=3,
                changes={"eval_every": 1_000},
                groups=_SPLIT,
                seed_blocks=(
                    SeedBlock(
                        "seeds3_5",
                        first_seed=3,
                        seeds=3,
                        groups=(
                            ("td3", "std3_c_fix"),
                            ("td3", "std3_s_fix", "std3_c_lin"),
                            ("td3", "std3_s_lin", "std3_s_adapt", "std3_c_adapt"),
                        ),
                        reason="added to tell a stuck seed from a 3-seed sample",
                    ),
                ),
            ),
            EnvPlan("inverted_double_pendulum", "quick", seeds=3, groups=_SPLIT),
            # Three groups of three, about 35 min each; the adaptive ones last, so that
            # group 1's TD3 calibrates their band (presets.TD3_ROUGHNESS).
            EnvPlan("mountain_car_continuous", "quick", seeds=3, groups=_SPLIT3),
            # The locomotion rows: the paper's settings (Tables 3 and 4: 10 000 warm-up
            # steps, N(0, 0.1), γ = 0.98, buffer 2·10⁵, 400×300, E = 5) on the default mjx
            # backend, at a budget measured first (`Budget`, `--budget`). An evaluation every
            # 2 500 steps: the last 20 % of 200 000 steps holds 16 per seed, of 300 000 24
            # (the paper's 1 000 000 steps at k_e = 5 000 hold 40), so that B = 5 selects.
            # TD3's rows are the budget piece's; the six others train one per group.
            *(
                EnvPlan(
                    env,
                    "paper",
                    seeds=3,
                    changes={"eval_every": 2_500},
                    groups=_ONE_EACH,
                    budget=Budget(floor, (200_000, 300_000), *LOCOMOTION_BUDGETS.get(env, ())),
                    td3_from_budget=True,
                )
                for env, floor in LOCOMOTION_FLOORS.items()
            ),
        )
    },
    "paper": {
        env: EnvPlan(env, "paper", seeds=5)
        for env in (
            "pendulum",
            "inverted_pendulum_swingup",
            "inverted_double_pendulum",
            "mountain_car_continuous",
            "hopper",
            "walker2d",
            "ant",
        )
    },
}

# Table 2 of the paper: env → variant → ((performance %, ±), (roughness %, ±)) vs TD3.
PAPER_NAMES = {
    "ant": "Ant",
    "hopper": "Hopper",
    "inverted_double_pendulum": "IDP",
    "inverted_pendulum_swingup": "IPS",
    "mountain_car_continuous": "MCC",
    "pendulum": "Pendulum",
    "walker2d": "Walker",
}
_PAPER_ROWS = {  # the paper's columns: TD3, S,fix, S,lin, S,adapt, C,fix, C,lin, C,adapt
    "ant": (
        "0.00 4.92 -21.87 5.33 -11.47 7.29 -20.26 38.03 -4.00 8.68 -1.62 6.29 -1.19 3.62",
        "0.00 9.89 -83.93 1.02 -83.46 1.97 -63.53 18.81 -84.62 1.91 -87.04 1.65 -55.17 5.64",
    ),
    "hopper": (
        "0.00 4.18 -4.92 5.76 -0.86 4.47 -2.25 3.50 9.70 2.60 -2.48 4.11 2.72 5.74",
        "0.00 27.74 -70.23 4.62 -65.40 8.73 -43.37 8.60 -66.12 8.95 -75.98 8.93 -48.31 7.49",
    ),
    "inverted_double_pendulum": (
        "0.00 0.02 -0.06 0.01 -0.03 0.02 -0.02 0.04 -0.02 0.03 -0.01 0.02 -0.02 0.02",
        "0.00 58.45 -97.82 0.69 -97.31 1.10 -16.07 88.20 -98.66 2.29 -98.92 1.70 -33.76 42.98",
    ),
    "inverted_pendulum_swingup": (
        "0.00 0.09 -2.58 2.65 -0.95 0.46 -0.04 0.07 -0.08 0.21 -0.19 0.24 -0.15 0.17",
        "0.00 146.19 -99.70 0.22 -98.61 0.64 -0.27 139.53 -99.74 0.20 -99.38 0.40 -68.86 36.79",
    ),
    "mountain_car_continuous": (
        "0.00 0.15 -19.21 40.61 0.72 0.23 0.24 0.11 0.36 0.10 0.35 0.09 -20.10 40.00",
        "0.00 63.12 -74.66 14.05 -71.53 5.11 -33.44 24.95 -68.87 2.37 -69.75 4.27 -20.68 69.77",
    ),
    "pendulum": (
        "0.00 26.96 -3.35 28.93 -4.37 28.59 -1.40 29.14 -1.52 26.10 -0.36 26.57 -2.31 26.73",
        "0.00 114.96 -98.81 0.51 -98.75 0.51 -38.01 82.90 -98.17 1.22 -98.74 0.74 13.20 125.25",
    ),
    "walker2d": (
        "0.00 4.55 -2.16 2.94 1.02 3.21 -1.60 6.16 2.18 5.32 -1.78 3.80 -1.82 3.44",
        "0.00 18.60 -77.15 2.55 -77.42 3.22 -48.39 9.01 -76.94 4.24 -82.79 4.38 -52.17 11.10",
    ),
}
METRICS = ("performance", "roughness")


def _paper_cells(row: str) -> dict[str, tuple[float, float]]:
    numbers = [float(x) for x in row.split()]
    return {v: (numbers[2 * i], numbers[2 * i + 1]) for i, v in enumerate(ALL_VARIANTS)}


PAPER_TABLE2: dict[str, dict[str, dict[str, tuple[float, float]]]] = {
    env: {metric: _paper_cells(row) for metric, row in zip(METRICS, rows)}
    for env, rows in _PAPER_ROWS.items()
}


# ----- the table ----------------------------------------------------------------------------
def bold_cells(cells: Mapping[str, tuple[float, float]], higher_is_better: bool) -> set[str]:
    """The variants printed in bold in a row of (mean, std) cells: the best mean and every
    mean within the best cell's std of it."""
    sign = 1.0 if higher_is_better else -1.0
    best = max(cells, key=lambda v: sign * cells[v][0])
    best_mean, best_std = cells[best]
    return {v for v, (mean, _) in cells.items() if abs(mean - best_mean) <= best_std + 1e-9}


def best_counts(
    table: Mapping[str, Mapping[str, Mapping[str, tuple[float, float]]]],
) -> dict[str, int]:
    """The "# Best" row: per variant, the envs where it is bold in performance and in
    roughness; for the adaptive variants, the envs where it is bold in performance."""
    counts = dict.fromkeys(ALL_VARIANTS, 0)
    for rows in table.values():
        performance = bold_cells(rows["performance"], higher_is_better=True)
        roughness = bold_cells(rows["roughness"], higher_is_better=False)
        for variant in ALL_VARIANTS:
            if variant in ADAPTIVE:
                counts[variant] += variant in performance
            else:
                counts[variant] += variant in performance and variant in roughness
    return counts


def relative_cells(env_summary: Mapping[str, Any]) -> dict[str, dict[str, tuple[float, float]]]:
    """(mean, std) as % of TD3's mean, per metric and variant, from `summary.summarize`."""
    keys = {"performance": "reward_per_step", "roughness": "roughness"}
    return {
        metric: {
            v: (s[f"{key}_change_pct"], s[f"{key}_std_pct"])
            for v, s in env_summary["variants"].items()
        }
        for metric, key in keys.items()
    }


PAPER_SEEDS = 5  # the paper's runs per cell (sec. 5.1)


def agreement(
    ours: Mapping[str, tuple[float, float]],
    paper: Mapping[str, tuple[float, float]],
    seeds: int,
) -> dict[str, dict[str, Any]]:
    """Per variant but TD3 (whose cells are 0 ± its own spread by definition), whether our
    cell agrees with the paper's: |ours − paper| ≤ 2·√(s²/n + s_p²/n_p), the two means'
    difference within twice its standard error, s and s_p the cells' stds (in % of TD3's
    mean), n our seeds and n_p = 5 the paper's."""
    cells = {}
    for v, (mean, std) in ours.items():
        if v == "td3" or v not in paper:
            continue
        p_mean, p_std = paper[v]
        bound = 2.0 * math.sqrt(std**2 / seeds + p_std**2 / PAPER_SEEDS)
        difference = mean - p_mean
        cells[v] = {"difference": difference, "bound": bound, "agrees": abs(difference) <= bound}
    return cells


_MACHINE_FIELDS = ("processor", "cpu_id", "simd", "machine", "platform", "jax", "xla_flags")


def _same_machine(first: Mapping[str, Any] | None, here: Mapping[str, Any] | None) -> bool:
    """Whether two groups' timings name one machine, whose programs round alike: the same CPU
    (name, family/model/stepping, SIMD extensions: `machine.cpu_identity`), platform, JAX
    and `XLA_FLAGS` (they choose the dots' kernels; timings from before they were recorded
    compiled with YNNPACK's dots). Timings from before the CPU's identity was recorded cannot
    tell two CPUs of one name apart (a masked "AMD EPYC" with AVX-512 or without), so they
    never count as the same."""
    a, b = (first or {}).get("machine"), (here or {}).get("machine")
    if not a or not b or a.get("cpu_id") is None or b.get("cpu_id") is None:
        return False
    return all(a.get(k) == b.get(k) for k in _MACHINE_FIELDS)


def _machine_names(timings: Mapping[str, Mapping[str, Any]]) -> dict[str, str]:
    """group → its processor, with as many of the platform, the CPU's identity and its SIMD
    extensions as it takes to tell the groups apart (two hosts of one processor name may
    round differently)."""
    machines = {name: (t.get("machine") or {}) for name, t in sorted(timings.items())}
    names: dict[str, str] = {}
    for fields in (("processor",), ("processor", "platform"), _MACHINE_FIELDS):
        names = {
            name: ", ".join(str(m.get(k) or f"{k} not recorded") for k in fields)
            for name, m in machines.items()
        }
        if len(set(names.values())) == len(names):
            break
    return names


def _read_group(env_dir: str, name: str) -> dict[str, Any]:
    """One group's spec, metrics rows, TD3's rows and timing (None when not recorded)."""
    path = os.path.join(env_dir, name)
    group_dir = RunDir(path)
    spec = group_dir.read_spec()
    timing = None
    timing_path = os.path.join(path, "timing.json")
    if os.path.exists(timing_path):
        with open(timing_path) as f:
            timing = json.load(f)
    rows = group_dir.read_metrics()
    return {
        "name": name,
        "path": path,
        "variants": spec.variant_names,
        "seeds": spec.seeds,
        "total_steps": spec.config.total_steps,
        "rows": rows,
        "td3_rows": [r for r in rows if r["variant"] == "td3"],
        "timing": timing,
        "config": spec.config,
    }


def _merge_seed_set(groups: list[dict[str, Any]], plan: EnvPlan) -> dict[str, Any]:
    """The groups of one seed set merged: each variant's rows from the last group that
    trained it (`replaced` says which rows a rerun replaced), TD3's from the first group.

    TD3's rows must be equal in every group trained on the same machine (`_same_machine`).
    On another machine XLA's CPU code may round differently (groups of the double pendulum
    trained on an Intel Xeon and on an AMD EPYC differ from the first evaluation on), so
    there they may differ, and `td3_per_group` is set: each group's variants are then
    compared with that group's own TD3 (`env_summary_of`)."""
    td3_per_group = False
    for group in groups[1:]:
        if group["td3_rows"] and group["td3_rows"] != groups[0]["td3_rows"]:
            if _same_machine(groups[0]["timing"], group["timing"]):
                raise ValueError(
                    f"{group['path']}: TD3's rows differ from the first group's of its seeds, "
                    "on the same machine (not one seed set)"
                )
            td3_per_group = True
    owner = {"td3": groups[0]["name"]}
    replaced: dict[str, dict[str, Any]] = {}
    for group in groups:
        for v in group["variants"]:
            if v == "td3":
                continue
            if v in owner:
                entry = replaced.setdefault(group["name"], {"variants": [], "groups": []})
                entry["variants"].append(v)
                if owner[v] not in entry["groups"]:
                    entry["groups"].append(owner[v])
            owner[v] = group["name"]
    reasons = {r.name: r.reason for r in plan.reruns}
    for name, entry in replaced.items():
        entry["reason"] = reasons.get(name, "")
    for group in groups:
        group["owns"] = [v for v in group["variants"] if owner.get(v) == group["name"]]
        if "td3" not in group["owns"]:  # each group's own TD3, for `td3_per_group`
            group["owns"].insert(0, "td3")
    by_name = {g["name"]: g for g in groups}
    return {
        "seeds": groups[0]["seeds"],
        "groups": groups,
        "rows": [r for g in groups for r in g["rows"] if owner.get(r["variant"]) == g["name"]],
        "variants": [v for v in ALL_VARIANTS if v in owner],
        "configs": {v: by_name[name]["config"] for v, name in owner.items()},
        "owner": owner,
        "td3_per_group": td3_per_group,
        "replaced": replaced,
    }


# Config fields in which the budget piece may differ from the row's groups and still be
# TD3's row: its length (the row takes its first total_steps), the adaptive band (which TD3
# does not read) and the regulariser terms a TD3-only program leaves out.
_BUDGET_MAY_DIFFER = ("total_steps", "rho_min", "rho_max", "use_smoothing", "use_spatial")


def _budget_as_td3_group(env_dir: str, plan: EnvPlan, first: Mapping[str, Any]) -> dict[str, Any]:
    """The env's budget piece (`budget_dir`) read as the group that holds TD3's rows: its
    rows up to the row's total_steps, checked to be trained with the row's config otherwise
    (`_BUDGET_MAY_DIFFER`) and the same seeds."""
    scale_dir = os.path.dirname(os.path.normpath(env_dir))
    path = os.path.join(scale_dir, "budget", plan.env)
    if not os.path.isdir(path):
        raise ValueError(f"{env_dir}: TD3's rows come from the budget piece, and {path} is missing")
    group = _read_group(os.path.dirname(path), plan.env)
    total_steps = first["total_steps"]
    theirs = dataclasses.replace(first["config"], **{
        f: getattr(group["config"], f) for f in _BUDGET_MAY_DIFFER
    })  # fmt: skip
    if theirs != group["config"] or group["total_steps"] < total_steps:
        raise ValueError(
            f"{path}: the budget piece was trained with another config than {first['path']} "
            f"(beyond {', '.join(_BUDGET_MAY_DIFFER)}), so it cannot be TD3's row"
        )
    if group["seeds"] != first["seeds"]:
        raise ValueError(f"{path}: the budget piece's seeds differ from {first['path']}'s")
    rows = [r for r in group["rows"] if r["step"] <= total_steps]
    return dict(
        group,
        name="budget",
        rows=rows,
        td3_rows=rows,
        total_steps=total_steps,
        config=dataclasses.replace(group["config"], total_steps=total_steps),
    )


def _seed_text(seeds: Sequence[int]) -> str:
    """0-2 for a contiguous seed set, else the seeds by commas."""
    seeds = sorted(seeds)
    if len(seeds) > 1 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}–{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def load_env_results(env_dir: str, plan: EnvPlan) -> dict[str, Any] | None:
    """The merged metrics rows, seeds, total steps, timings and groups of one env's results,
    and the config of the group whose adaptive variants the table shows, or None when there
    are none.

    Groups load in the plan's training order (others after, by name) and are merged per
    seed set (`_merge_seed_set`: reruns, TD3's check). Seed sets must not overlap, and all
    groups share one budget. The first seed set is the table's; a later one (a plan's
    `SeedBlock`) is pooled with it once it holds the same variants, each trained with the
    same config as in the first (else it is refused); until then it is `pending`. Seed sets
    can be pooled only where TD3 agrees within each (no `td3_per_group`)."""
    present = sorted(d for d in os.listdir(env_dir) if os.path.isdir(os.path.join(env_dir, d)))
    planned = plan.group_names()
    names = [n for n in planned if n in present] + [n for n in present if n not in planned]
    if not names:
        return None
    groups = [_read_group(env_dir, name) for name in names]
    total_steps = groups[0]["total_steps"]
    if plan.td3_from_budget:
        groups.insert(0, _budget_as_td3_group(env_dir, plan, groups[0]))
    by_seeds: dict[tuple[int, ...], list[dict[str, Any]]] = {}
    for group in groups:
        if group["total_steps"] != total_steps:
            raise ValueError(f"{group['path']}: total_steps differ from the env's other groups")
        clash = [s for s in by_seeds if s != group["seeds"] and set(s) & set(group["seeds"])]
        if clash:
            raise ValueError(
                f"{group['path']}: its seeds {list(group['seeds'])} overlap another group's "
                f"{list(clash[0])} without being the same seed set"
            )
        by_seeds.setdefault(group["seeds"], []).append(group)
    first, *more = [_merge_seed_set(gs, plan) for gs in by_seeds.values()]
    pooled, pending = [first], []
    for seed_set in more:
        (pooled if seed_set["variants"] == first["variants"] else pending).append(seed_set)
    for seed_set in pooled[1:]:
        for v in first["variants"]:
            if seed_set["configs"][v] != first["configs"][v]:
                raise ValueError(
                    f"{os.path.join(env_dir, seed_set['owner'][v])}: {v} was trained with "
                    f"another config than in {first['owner'][v]}; seeds pool only at one config"
                )
    if len(pooled) > 1 and any(s["td3_per_group"] for s in pooled):
        raise ValueError(
            f"{env_dir}: seed sets pool only where TD3's rows agree within each; "
            "groups trained on different machines hold them"
        )
    shown = {first["owner"][v] for v in ADAPTIVE if v in first["owner"]}
    config = [g for g in first["groups"] if g["name"] in shown or not shown][-1]["config"]
    pooled_groups = [g for s in pooled for g in s["groups"]]
    reasons = {tuple(b.seed_range()): b.reason for b in plan.seed_blocks}
    return {
        "rows": [r for s in pooled for r in s["rows"]],
        "variants": first["variants"],
        "seeds": tuple(sorted(seed for s in pooled for seed in s["seeds"])),
        "total_steps": total_steps,
        # The table's ρ_m, ρ_M and the adaptive figure's band are those the adaptive
        # variants shown ran with (the latest group's of them): a group trained before the
        # band was calibrated holds an older one.
        "config": config,
        "timings": {g["name"]: g["timing"] for g in pooled_groups if g["timing"] is not None},
        "groups": pooled_groups,
        "td3_per_group": first["td3_per_group"],
        "replaced": {k: v for s in pooled for k, v in s["replaced"].items()},
        "seed_sets": [
            {
                "seeds": list(s["seeds"]),
                "groups": [g["name"] for g in s["groups"]],
                "reason": reasons.get(tuple(s["seeds"]), ""),
            }
            for s in pooled
        ],
        "pending": [
            {
                "seeds": list(s["seeds"]),
                "groups": [g["name"] for g in s["groups"]],
                "variants": s["variants"],
            }
            for s in pending
        ],
    }


def env_summary_of(loaded: Mapping[str, Any], best: int, last: float) -> dict[str, Any]:
    """`summary.summarize` of one env's `load_env_results`: of the merged rows, or, where
    TD3 differs between groups, of each group on its own (each variant against its own
    group's TD3; TD3's cells from the first group)."""
    seeds, total_steps = loaded["seeds"], loaded["total_steps"]
    if not loaded["td3_per_group"]:
        return summary.summarize(loaded["rows"], loaded["variants"], seeds, total_steps, best, last)
    merged: dict[str, Any] | None = None
    for group in loaded["groups"]:
        variants = [v for v in ALL_VARIANTS if v in group["owns"]]
        mine = summary.summarize(group["rows"], variants, seeds, total_steps, best, last)
        if merged is None:
            merged = dict(mine, variants=dict(mine["variants"]), td3_by_group={})
        else:
            merged["variants"].update((v, s) for v, s in mine["variants"].items() if v != "td3")
        merged["td3_by_group"][group["name"]] = mine["variants"]["td3"]
    assert merged is not None
    merged["variants"] = {v: merged["variants"][v] for v in ALL_VARIANTS if v in merged["variants"]}
    return merged


def _cell(mean: float, std: float, bold: bool) -> str:
    text = f"{mean:+.2f} ± {std:.2f}"
    return f"**{text}**" if bold else text


def load_results(results_dir: str, scale: str) -> dict[str, dict[str, Any]]:
    """`load_env_results` of every env of the scale's plan with results under
    `results_dir/scale` (other directories there, such as the highway's, are not Table 2's)."""
    scale_dir = os.path.join(results_dir, scale)
    plans = SCALES[scale]
    envs = sorted(e for e in plans if os.path.isdir(os.path.join(scale_dir, e)))
    loaded = {env: load_env_results(os.path.join(scale_dir, env), plans[env]) for env in envs}
    return {env: results for env, results in loaded.items() if results is not None}


def build_table(results: Mapping[str, Mapping[str, Any]], scale: str) -> tuple[str, dict[str, Any]]:
    """table2 markdown and JSON of the envs' `load_results`."""
    report: dict[str, Any] = {"scale": scale, "envs": {}}
    complete: dict[str, dict[str, dict[str, tuple[float, float]]]] = {}
    for env, loaded in results.items():
        best, last = summary.default_protocol(env)
        env_summary = env_summary_of(loaded, best, last)
        cells = relative_cells(env_summary)
        config: TrainConfig = loaded["config"]
        report["envs"][env] = {
            "seeds": list(loaded["seeds"]),
            "total_steps": loaded["total_steps"],
            "warmup_steps": config.warmup_steps,
            "eval_every": config.eval_every,
            "rho_min": config.rho_min,
            "rho_max": config.rho_max,
            "protocol": env_summary["protocol"],
            "relative": cells,
            "paper": PAPER_TABLE2.get(env),
            "summary": env_summary["variants"],
            "timings": loaded["timings"],
        }
        if env in PAPER_TABLE2:
            report["envs"][env]["agreement"] = {
                metric: agreement(cells[metric], PAPER_TABLE2[env][metric], len(loaded["seeds"]))
                for metric in METRICS
            }
        if SCALES[scale][env].td3_from_budget:
            report["envs"][env]["td3_from_budget"] = True
        if loaded["replaced"]:
            report["envs"][env]["replaced"] = loaded["replaced"]
        if len(loaded["seed_sets"]) > 1:
            report["envs"][env]["seed_sets"] = loaded["seed_sets"]
        if loaded["pending"]:
            report["envs"][env]["pending"] = loaded["pending"]
        if loaded["td3_per_group"]:
            report["envs"][env]["td3_by_group"] = env_summary["td3_by_group"]
            report["envs"][env]["machines"] = _machine_names(loaded["timings"])
        if len(loaded["variants"]) == len(ALL_VARIANTS):
            complete[env] = cells
    report["best_counts"] = best_counts(complete)
    report["paper_best_counts"] = best_counts({e: PAPER_TABLE2[e] for e in complete})
    return _markdown(report, complete), report


def _markdown(report: dict[str, Any], complete: Mapping[str, Any]) -> str:
    header = "| env | " + " | ".join(ALL_VARIANTS) + " |"
    rule = "|---" * (len(ALL_VARIANTS) + 1) + "|"
    lines = [
        f"# Table 2 at `--scale {report['scale']}`",
        "",
        "Generated by `python -m benchmarks.paper_table2` from the `metrics.csv` files under",
        f"`results/{report['scale']}/`. Per seed, the best B evaluations by reward per step R̃ in",
        "the last T_B of training, pooled over seeds; each cell is the mean as a % change of",
        "TD3's mean ± the std as a % of TD3's mean. Bold: the best mean of the row and every",
        "mean within the best's std of it. *(paper: …)* is the paper's Table 2 cell.",
        "",
    ]
    titles = {
        "performance": "Average performance R̃ (↑) [% vs TD3]",
        "roughness": "Average roughness ρ̃ (↓) [% vs TD3]",
    }
    for metric in METRICS:
        lines += [f"## {titles[metric]}", "", header, rule]
        for env, entry in report["envs"].items():
            cells = entry["relative"][metric]
            bold = bold_cells(cells, higher_is_better=metric == "performance")
            paper = (entry["paper"] or {}).get(metric, {})
            row = []
            for v in ALL_VARIANTS:
                if v not in cells:
                    row.append("–")
                    continue
                text = _cell(*cells[v], v in bold)
                if v in paper:
                    text += f" *(paper {paper[v][0]:+.2f} ± {paper[v][1]:.2f})*"
                row.append(text)
            mark = " ¶" if entry.get("td3_from_budget") else ""
            mark += " †" if "td3_by_group" in entry else ""
            mark += " ‡" if "replaced" in entry else ""
            mark += " §" if "seed_sets" in entry or "pending" in entry else ""
            lines.append(f"| {env}{mark} | " + " | ".join(row) + " |")
        lines.append("")
    for env, entry in report["envs"].items():
        if entry.get("td3_from_budget"):
            lines += [
                f"¶ {env}: TD3's row is its budget piece's (`results/{report['scale']}/budget/"
                f"{env}/`, its first {entry['total_steps']} steps), trained once in a program",
                "without the regularisers' terms; each other variant trained in a group of its",
                "own, with the same config and seeds.",
                "",
            ]
        if "td3_by_group" in entry:
            machines = "; ".join(f"{g}: {m}" for g, m in entry["machines"].items())
            lines += [
                f"† {env}: its groups were trained on different machines ({machines}), whose",
                "XLA CPU code rounds differently, so TD3 differs between them; each group's",
                "variants are compared with the TD3 of their own group (TD3's cells: the first",
                "group's).",
                "",
            ]
        for name, replaced in entry.get("replaced", {}).items():
            why = f" ({replaced['reason']})" if replaced["reason"] else ""
            lines += [
                f"‡ {env}: {', '.join(replaced['variants'])} are group {name}'s{why}; they",
                f"replace the rows of group {', '.join(replaced['groups'])}, whose raw results",
                f"stay under `results/{report['scale']}/{env}/`.",
                "",
            ]
        if "seed_sets" in entry:
            sets = "; ".join(
                f"seeds {_seed_text(s['seeds'])} from {', '.join(s['groups'])}"
                + (f" ({s['reason']})" if s["reason"] else "")
                for s in entry["seed_sets"]
            )
            lines += [
                f"§ {env}: pooled over {sets}. TD3's rows are checked equal within each seed",
                "set; every variant ran with one config in all of them.",
                "",
            ]
        for block in entry.get("pending", []):
            lines += [
                f"§ {env}: seeds {_seed_text(block['seeds'])} ({', '.join(block['groups'])}) "
                f"hold only {', '.join(block['variants'])} so far; they join the table",
                "when they hold every variant of its seeds.",
                "",
            ]
    counts, paper_counts = report["best_counts"], report["paper_best_counts"]

    def count(v: str, c: Mapping[str, int]) -> str:
        return f"– ({c[v]})" if v in ADAPTIVE else str(c[v])

    lines += [
        f"## # Best over the {len(complete)} complete envs ({', '.join(complete) or 'none'})",
        "",
        "| | " + " | ".join(ALL_VARIANTS) + " |",
        "|---" * (len(ALL_VARIANTS) + 1) + "|",
        "| ours | " + " | ".join(count(v, counts) for v in ALL_VARIANTS) + " |",
        "| paper, same envs | " + " | ".join(count(v, paper_counts) for v in ALL_VARIANTS) + " |",
        "",
        "## Agreement with the paper",
        "",
        "A cell agrees when |ours − paper| ≤ 2·√(s²/n + s_p²/5): the two means differ by at",
        "most twice the standard error of their difference (s, s_p the cells' stds in % of",
        "TD3's mean, n our seeds, 5 the paper's). Each env has 12 cells (6 variants × 2).",
        "",
        "| env | performance | roughness | agreeing | differing cells (ours − paper, bound) |",
        "|---|---|---|---|---|",
    ]
    for env, e in report["envs"].items():
        if "agreement" not in e:
            continue
        agreeing = {m: sum(c["agrees"] for c in e["agreement"][m].values()) for m in METRICS}
        compared = sum(len(e["agreement"][m]) for m in METRICS)
        off = "; ".join(
            f"{v} {m[:4]}. {c['difference']:+.1f} (±{c['bound']:.1f})"
            for m in METRICS
            for v, c in e["agreement"][m].items()
            if not c["agrees"]
        )
        lines.append(
            f"| {env} | {agreeing['performance']}/{len(e['agreement']['performance'])} | "
            f"{agreeing['roughness']}/{len(e['agreement']['roughness'])} | "
            f"{sum(agreeing.values())}/{compared} | {off or '–'} |"
        )
    lines += [
        "",
        "## Budgets and wall times",
        "",
        "| env | seeds | steps | warm-up | eval every | ρ_m, ρ_M | group: wall time |",
        "|---|---|---|---|---|---|---|",
    ]
    for env, e in report["envs"].items():
        walls = ", ".join(
            f"{g}: {t['wall_s'] / 60:.1f} min" for g, t in sorted(e["timings"].items())
        )
        lines.append(
            f"| {env} | {len(e['seeds'])} | {e['total_steps']} | {e['warmup_steps']} | "
            f"{e['eval_every']} | {e['rho_min']}, {e['rho_max']} | {walls} |"
        )
    return "\n".join(lines) + "\n"


def write_table(results_dir: str, scale: str) -> list[str]:
    """Rewrite table2[_SCALE].md/.json and the Fig. 5 PNG of each env from the results;
    returns the paths written."""
    results = load_results(results_dir, scale)
    markdown, report = build_table(results, scale)
    suffix = "" if scale == "cpu" else f"_{scale}"
    stem = os.path.join(results_dir, f"table2{suffix}")
    write_atomic(stem + ".md", markdown)
    write_atomic(stem + ".json", json.dumps(report, indent=2) + "\n")
    written = [stem + ".md", stem + ".json"]
    for env, loaded in results.items():
        path = os.path.join(results_dir, f"fig5{suffix}_{env}.png")
        seeds = len(loaded["seeds"])
        title = f"{env}, {seeds} seeds, {loaded['total_steps']} steps"
        written.append(plots.write_smoothed_curves(path, loaded["rows"], loaded["variants"], title))
        adaptive = [v for v in ADAPTIVE if v in loaded["variants"]]
        if adaptive:
            config = loaded["config"]
            path = os.path.join(results_dir, f"adaptive{suffix}_{env}.png")
            band = (config.rho_min, config.rho_max)
            written.append(
                plots.write_adaptive_weights(path, loaded["rows"], adaptive, band, title)
            )
    return written


# ----- budgets ------------------------------------------------------------------------------
def choose_budget(
    rows: Sequence[Mapping[str, Any]], seeds: Sequence[int], budget: Budget, env: str
) -> dict[str, Any]:
    """The budget report of TD3's rows trained to the largest candidate: per candidate N,
    the protocol on the rows up to N as if the run had ended there (TD3's first N steps are
    the run at budget N), the median seed's mean of its B best late returns against the
    floor, TD3's pooled ρ̃ and the adaptive band it calibrates; and the chosen budget, the
    smallest candidate that reaches the floor (the largest, `reached` false, if none)."""
    best, last = summary.default_protocol(env)
    td3 = [r for r in rows if r["variant"] == "td3"]
    report: dict[str, Any] = {"env": env, "floor": budget.floor, "candidates": {}}
    for steps in budget.candidates:
        mine = [r for r in td3 if r["step"] <= steps]
        if not mine or max(r["step"] for r in mine) < steps:
            raise ValueError(f"{env}: TD3's rows stop before {steps} steps")
        stats = summary.summarize(mine, ["td3"], seeds, steps, best, last)["variants"]["td3"]
        window = [r for r in mine if r["step"] > (1.0 - last) * steps and r["seed"] == seeds[0]]
        report["candidates"][str(steps)] = {
            "median_seed_return": stats["median_seed_return"],
            "seed_returns": {s: v["best_return_mean"] for s, v in stats["per_seed"].items()},
            "reached": stats["median_seed_return"] >= budget.floor,
            "evaluations_in_window": len(window),
            "roughness_mean": stats["roughness_mean"],
            "roughness_std": stats["roughness_std"],
            "calibrated_band": list(presets.calibrated_thresholds(stats["roughness_mean"])),
        }
    reached = [int(n) for n, c in report["candidates"].items() if c["reached"]]
    report["chosen"] = min(reached) if reached else budget.candidates[-1]
    report["reached"] = bool(reached)
    return report


def budget_dir(results_dir: str, scale: str, env: str) -> str:
    """Where an env's budget piece lands: outside the env's row directory (it trains TD3
    alone to the largest candidate, not at the row's budget)."""
    return os.path.join(results_dir, scale, "budget", env)


def write_budget_report(dest: str, plan: EnvPlan) -> dict[str, Any]:
    """`choose_budget` of the budget piece in `dest`, written to dest/budget.json and a plot
    of TD3's return per seed with the floor and the candidates."""
    assert plan.budget is not None
    run_dir = RunDir(dest)
    spec = run_dir.read_spec()
    rows = run_dir.read_metrics()
    report = choose_budget(rows, spec.seeds, plan.budget, plan.env)
    write_atomic(os.path.join(dest, "budget.json"), json.dumps(report, indent=2) + "\n")
    plots.write_budget_curves(
        os.path.join(dest, "budget.png"),
        rows,
        plan.budget.floor,
        plan.budget.candidates,
        f"{plan.env}: TD3, {len(spec.seeds)} seeds; chosen budget {report['chosen']}",
    )
    return report


# ----- training -----------------------------------------------------------------------------
def group_config(
    plan: EnvPlan,
    args: argparse.Namespace,
    variants: Sequence[str],
    changes: Mapping[str, Any],
) -> TrainConfig:
    return _common.build_config(
        plan.env,
        args.set,
        preset=plan.preset,
        total_steps=args.total_steps,
        changes=changes,
        variants=",".join(variants),
    )


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scale", choices=sorted(SCALES), default="cpu")
    parser.add_argument("--envs", default=None, help="comma-separated (default: the scale's)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per variant (default: plan)")
    parser.add_argument("--total-steps", type=int, default=None, help="override the budget")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--work", default="runs/table2", help="where the run directories go")
    parser.add_argument("--results", default="results", help="where raw results and tables go")
    parser.add_argument("--resume", action="store_true", help="continue unfinished groups")
    parser.add_argument("--overwrite", action="store_true", help="retrain finished groups")
    parser.add_argument("--commit", action="store_true", help="git-commit each finished group")
    parser.add_argument("--table-only", action="store_true", help="only rewrite the tables")
    parser.add_argument(
        "--budget",
        action="store_true",
        help="train each env's budget piece (TD3 alone, to the largest candidate) and report "
        "the budget it chooses, instead of the row",
    )
    parser.add_argument(
        "--groups", default=None, help="comma-separated groups to train (default: every group)"
    )
    args = parser.parse_args(argv)
    plans = SCALES[args.scale]
    names = list(plans)
    if args.envs is not None:
        flag = f"--envs (of --scale {args.scale})"
        names = _common.choose_names(parser, args.envs, list(plans), flag)
    if args.seeds is not None and args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    args.plans = [plans[e] for e in names]
    if args.budget:
        without = [p.env for p in args.plans if p.budget is None]
        if without:
            parser.error(
                f"--budget: {', '.join(without)} has no budget to measure (envs with one: "
                f"{', '.join(e for e, p in plans.items() if p.budget) or 'none'})"
            )
        if args.groups is not None or args.table_only:
            parser.error("--budget trains the budget pieces only: no --groups, --table-only")
    if args.groups is not None:
        valid = sorted({g for plan in args.plans for g in plan.group_names()})
        args.groups = _common.choose_names(parser, args.groups, valid, "--groups")
        added = [g.name for p in args.plans for g in p.trained_groups() if g.seeds]
        if args.seeds is not None and set(args.groups) & set(added):
            parser.error(
                f"--seeds sets the plan's seeds from 0; seed-block groups "
                f"({', '.join(sorted(set(args.groups) & set(added)))}) have seeds of their own"
            )
    return args


def trained_groups(plan: EnvPlan, args: argparse.Namespace) -> list[Group]:
    """The plan's groups that `args` trains: with `--seeds`, the plan's seed blocks are left
    out (their seeds could overlap the ones asked for)."""
    return [g for g in plan.trained_groups() if args.seeds is None or g.seeds is None]


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    command = _pieces.command_line("benchmarks.paper_table2", argv)
    if args.table_only:
        for path in write_table(args.results, args.scale):
            print(f"wrote {path}")
        return
    _common.setup_process()
    if args.budget:
        train_budgets(args, command)
        return
    # Every group's config is built (and so checked) before anything trains.
    jobs = []
    for plan in args.plans:
        try:
            plan.row_changes()
        except ConfigError as err:
            sys.exit(f"error: {err}")
        for group in trained_groups(plan, args):
            if args.groups is not None and group.name not in args.groups:
                continue
            try:
                config = group_config(plan, args, group.variants, group.changes)
            except ConfigError as err:
                sys.exit(f"error: {plan.env}: {err}")
            work = os.path.join(args.work, args.scale, plan.env, group.name)
            dest = os.path.join(args.results, args.scale, plan.env, group.name)
            jobs.append((plan, group, config, work, dest))
    for plan, group, config, work, dest in jobs:
        name, variants = group.name, group.variants
        seeds = group.seeds or args.seeds or plan.seeds
        seed_text = _seed_text(range(group.first_seed, group.first_seed + seeds))
        print(f"== {plan.env} / {name}: {','.join(variants)} × seeds {seed_text}", flush=True)
        wall_s = _pieces.run_piece(
            config,
            variants,
            seeds,
            work,
            dest,
            command,
            resume=args.resume,
            overwrite=args.overwrite,
            first_seed=group.first_seed,
        )
        tables = write_table(args.results, args.scale)
        print(f"{plan.env} / {name}: {wall_s / 60:.1f} min; wrote {dest} and {tables[0]}")
        if args.commit:
            _pieces.git_commit(
                [dest, *tables],
                f"results: Table 2 at --scale {args.scale}, {plan.env} / {name} "
                f"({','.join(variants)} × seeds {seed_text}, {config.total_steps} steps, "
                f"{wall_s / 60:.1f} min)",
            )


def train_budgets(args: argparse.Namespace, command: str) -> None:
    """Train (or resume) each env's budget piece, then write and print its budget report."""
    jobs = []
    for plan in args.plans:
        try:
            config = group_config(plan, args, ("td3",), plan.budget_changes())
        except ConfigError as err:
            sys.exit(f"error: {plan.env}: {err}")
        work = os.path.join(args.work, args.scale, "budget", plan.env)
        jobs.append((plan, config, work, budget_dir(args.results, args.scale, plan.env)))
    for plan, config, work, dest in jobs:
        seeds = args.seeds or plan.seeds
        print(f"== {plan.env} / budget: td3 × seeds 0–{seeds - 1}, {config.total_steps} steps")
        wall_s = _pieces.run_piece(
            config, ("td3",), seeds, work, dest, command,
            resume=args.resume, overwrite=args.overwrite,
        )  # fmt: skip
        report = write_budget_report(dest, plan)
        for steps, c in report["candidates"].items():
            print(
                f"{plan.env}: at {steps} steps TD3's median seed {c['median_seed_return']:.1f} "
                f"({'≥' if c['reached'] else '<'} {plan.budget.floor:.0f}); pooled ρ̃ "
                f"{c['roughness_mean']:.4f} → band {c['calibrated_band']}"
            )
        print(f"{plan.env}: budget {report['chosen']} steps ({wall_s / 60:.1f} min)")
        if args.commit:
            _pieces.git_commit(
                [dest],
                f"results: {plan.env}'s budget piece (td3 × {seeds} seeds, "
                f"{config.total_steps} steps, {wall_s / 60:.1f} min): budget {report['chosen']}",
            )


if __name__ == "__main__":
    main()
