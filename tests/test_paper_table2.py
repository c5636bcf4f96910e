"""benchmarks/paper_table2.py: the paper's bold rule and # Best row, the table from raw
metrics, and a tiny `--scale paper` run end to end (resume, groups, tables, Fig. 5)."""

import json
import os
import pathlib
import shutil

import numpy as np
import pytest

from benchmarks import paper_table2 as t2
from std3_jax import summary
from std3_jax.provenance import cpu_identity, cpu_model
from std3_jax.rundir import RunDir, read_metrics

# Bold cells of the paper's Table 2, rows whose rounded values leave no tie at the border.
PAPER_BOLD = {
    ("ant", "performance"): {"td3", "std3_c_fix", "std3_c_lin", "std3_c_adapt"},
    ("ant", "roughness"): {"std3_c_lin"},
    ("hopper", "performance"): {"std3_c_fix"},
    ("hopper", "roughness"): {"std3_s_fix", "std3_c_lin"},
    ("pendulum", "performance"): set(t2.ALL_VARIANTS),
    ("pendulum", "roughness"): {"std3_s_fix", "std3_s_lin", "std3_c_lin"},
    ("walker2d", "roughness"): {"std3_c_lin"},
    ("mountain_car_continuous", "roughness"): {
        "std3_s_fix",
        "std3_s_lin",
        "std3_c_fix",
        "std3_c_lin",
    },
    ("inverted_pendulum_swingup", "roughness"): {"std3_s_fix", "std3_c_fix"},
}
# Bipedal, Lunar and Minitaur rows of Table 2 (envs we do not have), for the # Best row.
OTHER_ENVS = {
    "bipedal": (
        "0.00 0.88 -3.45 1.02 -0.24 1.24 -0.09 2.09 2.95 0.61 2.99 0.56 1.74 0.39",
        "0.00 7.61 -85.31 2.40 -84.45 3.05 -48.76 4.46 -82.08 4.78 -85.59 2.54 -53.15 5.64",
    ),
    "lunar": (
        "0.00 2.88 5.02 1.75 1.60 4.49 1.51 2.10 5.91 4.24 1.94 3.11 2.30 2.70",
        "0.00 32.70 -96.79 1.11 -96.96 1.26 -48.66 18.96 -91.13 2.44 -92.04 3.19 -48.00 25.37",
    ),
    "minitaur": (
        "0.00 15.42 -27.89 32.24 -23.32 22.35 3.15 27.48 25.84 9.73 -3.03 26.09 19.75 6.22",
        "0.00 16.36 -82.00 5.70 -76.02 6.79 -49.75 4.14 -59.03 4.63 -66.41 11.81 -52.63 4.38",
    ),
}


@pytest.mark.parametrize("env, metric", sorted(PAPER_BOLD))
def test_bold_rule_reproduces_the_papers_bold_cells(env, metric):
    cells = t2.PAPER_TABLE2[env][metric]
    assert t2.bold_cells(cells, higher_is_better=metric == "performance") == PAPER_BOLD[env, metric]


def test_best_row_of_the_paper():
    table = dict(t2.PAPER_TABLE2)
    for env, rows in OTHER_ENVS.items():
        table[env] = {m: t2._paper_cells(r) for m, r in zip(t2.METRICS, rows)}
    counts = t2.best_counts(table)
    # The paper's row: – 2 2 –(4) 1 5 –(5). The rule reproduces the bold cells of 18 of the
    # 20 rows; the two others add one each here: IDP performance is a tie after rounding
    # (C,fix −0.02 ± 0.03 against TD3's 0.00 ± 0.02), and on Lunar C,adapt (+2.30) lies within
    # the best's std (C,fix +5.91 ± 4.24) but is not bold in the paper.
    expected = dict(td3=0, std3_s_fix=2, std3_s_lin=2, std3_s_adapt=4, std3_c_fix=1 + 1)
    expected.update(std3_c_lin=5, std3_c_adapt=5 + 1)
    assert counts == expected


def test_plans_cover_every_variant_with_td3_in_each_group_or_from_the_budget():
    for plans in t2.SCALES.values():
        for plan in plans.values():
            held = [v for g in plan.groups for v in g]
            if plan.td3_from_budget:
                assert sorted(held + ["td3"]) == sorted(t2.ALL_VARIANTS)
            else:
                assert set(held) == set(t2.ALL_VARIANTS)
                assert all(g[0] == "td3" for g in plan.groups)
    assert set(t2.SCALES["paper"]) == set(t2.PAPER_NAMES)
    with pytest.raises(ValueError, match="seven variants"):
        t2.EnvPlan("pendulum", "quick", 1, groups=(("td3", "std3_c_lin"),))
    budget = t2.Budget(floor=1.0)
    with pytest.raises(ValueError, match="six variants other than td3"):
        t2.EnvPlan("hopper", "paper", 3, budget=budget, td3_from_budget=True)
    with pytest.raises(ValueError, match="needs a budget"):
        t2.EnvPlan("hopper", "paper", 3, groups=t2._ONE_EACH, td3_from_budget=True)
    plan = t2.EnvPlan(
        "hopper", "paper", 3, groups=t2._ONE_EACH, budget=budget, td3_from_budget=True
    )
    assert plan.group_names() == [v for v in t2.ALL_VARIANTS if v != "td3"]


def _read(path):
    return pathlib.Path(path).read_text()


def _spoil_first_row(path):
    """Set the eval return of a metrics.csv's first row (TD3's, seed 0's first) to 0."""
    lines = _read(path).splitlines()
    header, first = lines[0].split(","), lines[1].split(",")
    assert first[header.index("variant")] == "td3"
    first[header.index("eval_return")] = "0.0"
    pathlib.Path(path).write_text("\n".join([lines[0], ",".join(first), *lines[2:]]) + "\n")


TINY = [
    "--set", "warmup_steps=200", "--set", "eval_every=100", "--set", "eval_episodes=1",
    "--set", "batch_size=16", "--set", "buffer_size=400",
    "--set", "actor_hidden=16,16", "--set", "critic_hidden=16,16",
]  # fmt: skip


@pytest.mark.e2e
def test_tiny_paper_scale_run_writes_the_table_from_raw_metrics(tmp_path, monkeypatch):
    monkeypatch.setitem(
        t2.SCALES["paper"],
        "pendulum",
        t2.EnvPlan("pendulum", "paper", seeds=2, groups=t2._SPLIT),
    )
    work, results = str(tmp_path / "work"), str(tmp_path / "results")
    args = ["--scale", "paper", "--envs", "pendulum", "--total-steps", "400", *TINY]
    args += ["--work", work, "--results", results]
    t2.main(args)
    env_dir = os.path.join(results, "paper", "pendulum")
    assert sorted(os.listdir(env_dir)) == ["group1", "group2"]
    for group in ("group1", "group2"):
        assert sorted(os.listdir(os.path.join(env_dir, group))) == [
            "config.json", "metrics.csv", "summary.json", "timing.json"
        ]  # fmt: skip
    report = json.loads(_read(os.path.join(results, "table2_paper.json")))
    entry = report["envs"]["pendulum"]
    assert entry["seeds"] == [0, 1] and entry["total_steps"] == 400
    assert set(entry["relative"]["roughness"]) == set(t2.ALL_VARIANTS)
    # Every cell recomputes from the committed metrics.csv with the documented protocol.
    rows = []
    for group in ("group1", "group2"):
        mine = read_metrics(os.path.join(env_dir, group, "metrics.csv"))
        rows += [r for r in mine if r["variant"] != "td3" or group == "group1"]
    recomputed = summary.summarize(rows, t2.ALL_VARIANTS, [0, 1], 400, 5, 0.2)
    for v in t2.ALL_VARIANTS:
        s = recomputed["variants"][v]
        mean, std = entry["relative"]["performance"][v]
        assert mean == pytest.approx(s["reward_per_step_change_pct"])
        assert std == pytest.approx(s["reward_per_step_std_pct"])
        assert entry["relative"]["roughness"][v][0] == pytest.approx(s["roughness_change_pct"])
    assert entry["relative"]["performance"]["td3"][0] == 0.0
    assert entry["paper"]["roughness"]["std3_c_lin"] == [-98.74, 0.74]
    markdown = _read(os.path.join(results, "table2_paper.md"))
    assert "(paper -98.74 ± 0.74)" in markdown and "# Best over the 1 complete envs" in markdown
    for png in ("fig5_paper_pendulum.png", "adaptive_paper_pendulum.png"):
        assert os.path.getsize(os.path.join(results, png)) > 10_000

    # A directory of another benchmark beside the envs (paper_highway's) is not a Table 2 env.
    shutil.copytree(os.path.join(env_dir, "group1"), os.path.join(results, "paper", "highway", "x"))
    assert list(t2.load_results(results, "paper")) == ["pendulum"]
    # A second call finds both groups trained and leaves the results as they are.
    before = _read(os.path.join(env_dir, "group2", "timing.json"))
    t2.main(args)
    assert _read(os.path.join(env_dir, "group2", "timing.json")) == before
    # On a fresh machine (no run directories), --groups retrains one group alone; the other
    # group's results stay, and its TD3 rows still equal the retrained group's bit for bit.
    group1_metrics = _read(os.path.join(env_dir, "group1", "metrics.csv"))
    group2_metrics = _read(os.path.join(env_dir, "group2", "metrics.csv"))
    shutil.rmtree(work)
    shutil.rmtree(os.path.join(env_dir, "group2"))
    t2.main([*args, "--groups", "group2"])
    assert not os.path.exists(os.path.join(work, "paper", "pendulum", "group1"))
    assert _read(os.path.join(env_dir, "group1", "metrics.csv")) == group1_metrics
    assert _read(os.path.join(env_dir, "group2", "metrics.csv")) == group2_metrics
    assert list(t2.load_results(results, "paper")) == ["pendulum"]
    # TD3 rows that differ between groups (not one seed set) are refused.
    path = os.path.join(env_dir, "group2", "metrics.csv")
    _spoil_first_row(path)
    with pytest.raises(ValueError, match="differ from the first group's of its seeds, on the same"):
        t2.load_results(results, "paper")
    # Trained on another machine (where XLA's CPU code may round differently), group 2 may
    # differ; its variants are then compared with its own TD3.
    timing_path = os.path.join(env_dir, "group2", "timing.json")
    timing = json.loads(_read(timing_path))
    timing["machine"]["processor"] = "another CPU"
    pathlib.Path(timing_path).write_text(json.dumps(timing))
    loaded = t2.load_results(results, "paper")["pendulum"]
    assert loaded["td3_per_group"]
    t2.write_table(results, "paper")
    entry = json.loads(_read(os.path.join(results, "table2_paper.json")))["envs"]["pendulum"]
    assert set(entry["td3_by_group"]) == {"group1", "group2"}
    assert entry["machines"]["group2"] == "another CPU"
    group2 = read_metrics(path)
    own = summary.summarize(group2, ["td3", *t2._SPLIT[1][1:]], [0, 1], 400, 5, 0.2)
    for v in t2._SPLIT[1][1:]:
        mean, std = entry["relative"]["performance"][v]
        assert mean == pytest.approx(own["variants"][v]["reward_per_step_change_pct"])
    for v in t2._SPLIT[0]:  # group 1's cells, TD3's among them, stay as they were
        assert entry["relative"]["roughness"][v][0] == pytest.approx(
            recomputed["variants"][v]["roughness_change_pct"]
        )
    assert "† pendulum: its groups were trained on different machines" in _read(
        os.path.join(results, "table2_paper.md")
    )


def test_unfinished_group_needs_resume(tmp_path):
    work = tmp_path / "work" / "cpu" / "pendulum" / "group1"
    work.mkdir(parents=True)
    (work / "stray").write_text("x")
    with pytest.raises(SystemExit, match="--resume or --overwrite"):
        t2.main(["--envs", "pendulum", "--work", str(tmp_path / "work"), *TINY,
                 "--total-steps", "400", "--results", str(tmp_path / "r")])  # fmt: skip


def test_unknown_env_is_refused():
    with pytest.raises(SystemExit):
        t2.parse_args(["--scale", "cpu", "--envs", "halfcheetah"])


def test_unknown_group_is_refused_with_the_valid_ones(capsys):
    with pytest.raises(SystemExit):
        t2.parse_args(["--envs", "inverted_double_pendulum", "--groups", "group3"])
    assert "group1, group2" in capsys.readouterr().err


def test_exponential_smoothing_known_values():
    from std3_jax.plots import exponential_smoothing

    out = exponential_smoothing(np.array([[0.0, 10.0, 10.0]]), alpha=0.1)
    np.testing.assert_allclose(out, [[0.0, 1.0, 1.9]])


@pytest.mark.e2e
def test_a_rerun_replaces_its_variants_rows_and_band_in_the_table(tmp_path, monkeypatch):
    rerun = t2.Rerun(
        "adaptive",
        ("td3", "std3_c_adapt"),
        {"rho_min": 0.01, "rho_max": 0.02, "adapt_init_weight": 0.5},
        "a new band",
    )
    plan = t2.EnvPlan("pendulum", "paper", seeds=2, reruns=(rerun,))
    assert plan.group_names() == ["all", "adaptive"]
    monkeypatch.setitem(t2.SCALES["paper"], "pendulum", plan)
    work, results = str(tmp_path / "work"), str(tmp_path / "results")
    args = ["--scale", "paper", "--envs", "pendulum", "--total-steps", "400", *TINY]
    t2.main([*args, "--work", work, "--results", results])
    env_dir = os.path.join(results, "paper", "pendulum")
    assert sorted(os.listdir(env_dir)) == ["adaptive", "all"]
    first = read_metrics(os.path.join(env_dir, "all", "metrics.csv"))
    again = read_metrics(os.path.join(env_dir, "adaptive", "metrics.csv"))
    # Same machine, same seeds: the rerun's TD3 is the first group's bit for bit, and the
    # rerun's changes (its λ_0 and band) changed what its adaptive variant did.
    assert [r for r in again if r["variant"] == "td3"] == [
        r for r in first if r["variant"] == "td3"
    ]
    c_adapt = [r for r in again if r["variant"] == "std3_c_adapt"]
    assert c_adapt != [r for r in first if r["variant"] == "std3_c_adapt"]
    entry = json.loads(_read(os.path.join(results, "table2_paper.json")))["envs"]["pendulum"]
    assert (entry["rho_min"], entry["rho_max"]) == (0.01, 0.02)
    assert entry["replaced"] == {
        "adaptive": {"variants": ["std3_c_adapt"], "groups": ["all"], "reason": "a new band"}
    }
    rows = [r for r in first if r["variant"] != "std3_c_adapt"] + c_adapt
    recomputed = summary.summarize(rows, t2.ALL_VARIANTS, [0, 1], 400, 5, 0.2)
    for v in t2.ALL_VARIANTS:
        mean, _ = entry["relative"]["roughness"][v]
        assert mean == pytest.approx(recomputed["variants"][v]["roughness_change_pct"])
    markdown = _read(os.path.join(results, "table2_paper.md"))
    assert "| pendulum ‡ |" in markdown
    assert "‡ pendulum: std3_c_adapt are group adaptive's (a new band); they" in markdown


def test_rerun_groups_are_checked_and_can_be_chosen(monkeypatch):
    bad = t2.Rerun("again", ("std3_c_adapt",), {}, "")
    with pytest.raises(ValueError, match="td3 and variants"):
        t2.EnvPlan("pendulum", "quick", 1, reruns=(bad,))
    clash = t2.Rerun("all", ("td3", "std3_c_adapt"), {}, "")
    with pytest.raises(ValueError, match="names must differ"):
        t2.EnvPlan("pendulum", "quick", 1, reruns=(clash,))
    band = t2.Rerun("adaptive", ("td3", *t2.ADAPTIVE), {"rho_min": 0.09, "rho_max": 0.1}, "")
    plan = t2.EnvPlan("pendulum", "quick", 5, changes={"total_steps": 50_000}, reruns=(band,))
    monkeypatch.setitem(t2.SCALES["cpu"], "pendulum", plan)
    args = t2.parse_args(["--envs", "pendulum", "--groups", "adaptive"])
    assert args.groups == ["adaptive"]
    (group,) = [g for g in args.plans[0].trained_groups() if g.name == "adaptive"]
    assert group.variants == ("td3", *t2.ADAPTIVE)
    assert (group.changes["rho_min"], group.changes["rho_max"]) == (0.09, 0.1)
    assert group.changes["total_steps"] == 50_000


def test_the_cpu_pendulum_plan_is_the_papers_budget_with_the_band_calibrated_there():
    plan = t2.SCALES["cpu"]["pendulum"]
    assert plan.group_names() == ["group1", "group2"]
    assert (plan.seeds, plan.changes["total_steps"]) == (5, 100_000)
    # sec. 5.2 on TD3's ρ̃ 0.117 at 100 000 steps: ρ_M = ½ · 0.117, ρ_m = 0.9 ρ_M
    assert (plan.changes["rho_min"], plan.changes["rho_max"]) == (0.053, 0.059)
    group = plan.trained_groups()[1]
    args = t2.parse_args(["--envs", "pendulum"])
    config = t2.group_config(plan, args, group.variants, group.changes)
    assert (config.rho_min, config.rho_max, config.total_steps) == (0.053, 0.059, 100_000)


ZEN3 = "vendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 1\nmodel name\t: AMD EPYC\nstepping\t: 1\nflags\t\t: fpu sse4_2 avx fma avx2\n\nvendor_id\t: AuthenticAMD\n"  # noqa: E501
ZEN4 = ZEN3.replace("model\t\t: 1", "model\t\t: 17").replace("avx2", "avx2 avx512f avx512bw")


def test_cpu_identity_tells_two_cpus_of_one_masked_name_apart():
    assert cpu_identity(ZEN3) == {"cpu_id": "AuthenticAMD 25/1/1", "simd": "sse4_2 avx avx2 fma"}
    assert cpu_identity(ZEN4)["simd"] == "sse4_2 avx avx2 fma avx512f avx512bw"
    assert cpu_identity("") == {"cpu_id": None, "simd": None}
    assert cpu_model(ZEN3) == "AMD EPYC"  # the name, from the same first block


def test_groups_count_as_one_machine_only_when_the_cpu_identity_says_so():
    def timing(cpuinfo: str | None) -> dict:
        machine = {"processor": "AMD EPYC", "machine": "x86_64", "platform": "Linux-6", "jax": "0"}
        return {"machine": machine | (cpu_identity(cpuinfo) if cpuinfo is not None else {})}

    assert t2._same_machine(timing(ZEN3), timing(ZEN3))
    assert not t2._same_machine(timing(ZEN3), timing(ZEN4))  # AVX-512 rounds differently
    assert not t2._same_machine(timing(None), timing(ZEN3))  # a record from before cpu_id
    assert not t2._same_machine(None, timing(ZEN3))
    eigen = timing(ZEN3)
    eigen["machine"]["xla_flags"] = "--xla_cpu_experimental_ynn_fusion_type="
    assert not t2._same_machine(timing(ZEN3), eigen)  # recorded before the flags: YNNPACK's dots
    assert t2._same_machine(eigen, {"machine": dict(eigen["machine"])})
    names = t2._machine_names({"group1": timing(None), "group2": timing(ZEN4)})
    assert names["group1"].startswith("AMD EPYC, cpu_id not recorded")
    assert "AuthenticAMD 25/17/1, sse4_2 avx avx2 fma avx512f avx512bw" in names["group2"]
    assert t2._machine_names({"a": {"machine": {"processor": "X"}}}) == {"a": "X"}


def _block_plan(**changes) -> t2.EnvPlan:
    block = t2.SeedBlock("more", first_seed=1, seeds=1, groups=t2._SPLIT, reason="more seeds")
    return t2.EnvPlan("pendulum", "paper", seeds=1, seed_blocks=(block,), **changes)


def test_seed_blocks_are_checked_and_named_after_the_plans_groups():
    plan = _block_plan()
    assert plan.group_names() == ["all", "more_group1", "more_group2"]
    groups = plan.trained_groups()
    assert [(g.first_seed, g.seeds) for g in groups] == [(0, None), (1, 1), (1, 1)]
    assert groups[2].variants == t2._SPLIT[1]
    overlap = t2.SeedBlock("again", 0, 2, (t2.ALL_VARIANTS,), "")
    with pytest.raises(ValueError, match="must add new seeds"):
        t2.EnvPlan("pendulum", "paper", seeds=1, seed_blocks=(overlap,))
    short = t2.SeedBlock("short", 1, 1, (("td3", "std3_c_lin"),), "")
    with pytest.raises(ValueError, match="cover the seven"):
        t2.EnvPlan("pendulum", "paper", seeds=1, seed_blocks=(short,))
    rerun = t2.Rerun("adaptive", ("td3", "std3_c_adapt"), {}, "")
    with pytest.raises(ValueError, match="reruns cannot also add seed blocks"):
        _block_plan(reruns=(rerun,))
    # The swing-up's seeds 3-5 are such a block, after the table's seeds 0-2.
    swingup = t2.SCALES["cpu"]["inverted_pendulum_swingup"]
    (block,) = swingup.seed_blocks
    assert (swingup.seeds, list(block.seed_range())) == (3, [3, 4, 5])


def test_with_seeds_given_seed_blocks_are_left_out(monkeypatch):
    monkeypatch.setitem(t2.SCALES["paper"], "pendulum", _block_plan())
    args = t2.parse_args(["--scale", "paper", "--envs", "pendulum", "--seeds", "2"])
    assert [g.name for g in t2.trained_groups(args.plans[0], args)] == ["all"]
    with pytest.raises(SystemExit):
        t2.parse_args(["--scale", "paper", "--envs", "pendulum", "--seeds", "2",
                       "--groups", "more_group1"])  # fmt: skip


@pytest.mark.e2e
def test_a_seed_block_pools_into_the_table_once_it_holds_every_variant(tmp_path, monkeypatch):
    monkeypatch.setitem(t2.SCALES["paper"], "pendulum", _block_plan())
    work, results = str(tmp_path / "work"), str(tmp_path / "results")
    args = ["--scale", "paper", "--envs", "pendulum", "--total-steps", "400", *TINY]
    args += ["--work", work, "--results", results]
    env_dir = os.path.join(results, "paper", "pendulum")
    table = os.path.join(results, "table2_paper.json")

    t2.main([*args, "--groups", "all,more_group1"])
    # Seed 1 holds four of the seven variants: the table stays seed 0's and says why.
    entry = json.loads(_read(table))["envs"]["pendulum"]
    assert entry["seeds"] == [0] and "seed_sets" not in entry
    assert entry["pending"] == [
        {"seeds": [1], "groups": ["more_group1"], "variants": list(t2._SPLIT[0])}
    ]
    assert "§ pendulum: seeds 1 (more_group1) hold only td3, std3_s_fix" in _read(
        os.path.join(results, "table2_paper.md")
    )
    seed0 = read_metrics(os.path.join(env_dir, "all", "metrics.csv"))
    block1 = read_metrics(os.path.join(env_dir, "more_group1", "metrics.csv"))
    assert {r["seed"] for r in seed0} == {0} and {r["seed"] for r in block1} == {1}

    t2.main([*args, "--groups", "more_group2"])
    entry = json.loads(_read(table))["envs"]["pendulum"]
    assert entry["seeds"] == [0, 1] and "pending" not in entry
    assert entry["seed_sets"] == [
        {"seeds": [0], "groups": ["all"], "reason": ""},
        {"seeds": [1], "groups": ["more_group1", "more_group2"], "reason": "more seeds"},
    ]
    assert set(entry["timings"]) == {"all", "more_group1", "more_group2"}
    # The cells recompute from the committed rows of both seed sets, pooled.
    block2 = read_metrics(os.path.join(env_dir, "more_group2", "metrics.csv"))
    assert [r for r in block2 if r["variant"] == "td3"] == [
        r for r in block1 if r["variant"] == "td3"
    ]
    rows = seed0 + block1 + [r for r in block2 if r["variant"] != "td3"]
    recomputed = summary.summarize(rows, t2.ALL_VARIANTS, [0, 1], 400, 5, 0.2)
    for v in t2.ALL_VARIANTS:
        s = recomputed["variants"][v]
        assert entry["relative"]["performance"][v][0] == pytest.approx(
            s["reward_per_step_change_pct"]
        )
        assert entry["relative"]["roughness"][v][1] == pytest.approx(s["roughness_std_pct"])
    assert "pooled over seeds 0 from all; seeds 1 from more_group1, more_group2 (more seeds)" in (
        _read(os.path.join(results, "table2_paper.md"))
    )

    # A variant trained with another config in the added seeds is refused, ...
    config_path = os.path.join(env_dir, "more_group2", "config.json")
    original = _read(config_path)
    changed = json.loads(original)
    changed["config"]["tau"] = 0.5
    pathlib.Path(config_path).write_text(json.dumps(changed))
    with pytest.raises(ValueError, match="another config than in all"):
        t2.load_results(results, "paper")
    pathlib.Path(config_path).write_text(original)
    # ... and so is a TD3 of the added seeds that differs between their groups (same machine).
    path = os.path.join(env_dir, "more_group2", "metrics.csv")
    _spoil_first_row(path)
    with pytest.raises(ValueError, match="differ from the first group's of its seeds"):
        t2.load_results(results, "paper")


def test_the_committed_table_recomputes_from_the_committed_metrics():
    """results/table2.md and .json are what `--table-only` makes of results/cpu/ now."""
    results = pathlib.Path(__file__).resolve().parents[1] / "results"
    markdown, report = t2.build_table(t2.load_results(str(results), "cpu"), "cpu")
    assert markdown == _read(results / "table2.md")
    assert json.loads(json.dumps(report)) == json.loads(_read(results / "table2.json"))
    swingup = report["envs"]["inverted_pendulum_swingup"]
    assert swingup["seeds"] == [0, 1, 2, 3, 4, 5] and "pending" not in swingup
    assert [s["seeds"] for s in swingup["seed_sets"]] == [[0, 1, 2], [3, 4, 5]]


def _budget_rows(returns_by_seed, eval_every=2_500, last=300_000):
    """TD3 metrics rows every `eval_every` steps, each seed's return a function of the step."""
    return [
        {"step": step, "variant": "td3", "seed": seed, "eval_return": ret(step),
         "eval_reward_per_step": ret(step) / 1000, "eval_roughness": 0.2 + 0.001 * seed,
         "eval_smoothness": -0.1, "eval_fft_smoothness": 0.5}
        for step in range(10_000 + eval_every, last + 1, eval_every)
        for seed, ret in enumerate(returns_by_seed)
    ]  # fmt: skip


@pytest.mark.parametrize(
    "slopes, chosen, reached",
    [
        ((0.006, 0.004, 0.002), 200_000, True),  # the median seed: 800 at 200k, 1200 at 300k
        ((0.004, 0.0036, 0.002), 300_000, True),  # median 720 at 200k, 1080 at 300k
        ((0.003, 0.002, 0.001), 300_000, False),  # median 600 at 300k: not reached
    ],
)
def test_the_budget_is_the_smallest_candidate_whose_median_seed_reaches_the_floor(
    slopes, chosen, reached
):
    rows = _budget_rows([lambda step, a=a: a * step for a in slopes])
    floor = 1000.0 if chosen == 300_000 else 700.0
    report = t2.choose_budget(rows, (0, 1, 2), t2.Budget(floor=floor), "hopper")
    assert report["chosen"] == chosen and report["reached"] is reached
    at_200k = report["candidates"]["200000"]
    # The median seed's mean of its 5 best returns in (160 000, 200 000]: its last five.
    median_slope = sorted(slopes)[1]
    expected = np.mean([median_slope * s for s in range(190_000, 200_001, 2_500)])
    assert at_200k["median_seed_return"] == pytest.approx(expected)
    # At k_e = 2 500 the last 20 % holds 16 evaluations of 200 000 steps, 24 of 300 000.
    assert at_200k["evaluations_in_window"] == 16
    assert report["candidates"]["300000"]["evaluations_in_window"] == 24
    assert at_200k["roughness_mean"] == pytest.approx(0.201)
    assert at_200k["calibrated_band"] == list(t2.presets.calibrated_thresholds(0.201))


def test_the_budget_report_refuses_rows_that_stop_early():
    rows = _budget_rows([lambda step: step], last=250_000)
    with pytest.raises(ValueError, match="stop before 300000 steps"):
        t2.choose_budget(rows, (0,), t2.Budget(floor=1.0), "hopper")


def test_a_locomotion_row_trains_only_after_its_budget_is_measured(tmp_path, capsys):
    plan = t2.SCALES["cpu"]["hopper"]
    assert plan.budget.chosen is None or plan.budget.chosen in plan.budget.candidates
    if plan.budget.chosen is None:
        with pytest.raises(SystemExit, match="budget is not measured yet.*--budget"):
            t2.main(["--envs", "hopper", "--work", str(tmp_path / "w"),
                     "--results", str(tmp_path / "r")])  # fmt: skip
    with pytest.raises(SystemExit):
        t2.parse_args(["--envs", "pendulum", "--budget"])
    assert "pendulum has no budget to measure" in capsys.readouterr().err
    with pytest.raises(ValueError, match="takes total_steps from it"):
        t2.EnvPlan("hopper", "paper", 3, {"total_steps": 1}, budget=t2.Budget(floor=1.0))


@pytest.mark.e2e
def test_a_budget_piece_trains_td3_to_the_largest_candidate_and_reports(tmp_path, monkeypatch):
    plan = t2.EnvPlan(
        "pendulum", "paper", seeds=2, budget=t2.Budget(floor=-5000.0, candidates=(300, 400))
    )
    monkeypatch.setitem(t2.SCALES["cpu"], "pendulum", plan)
    work, results = str(tmp_path / "work"), str(tmp_path / "results")
    t2.main(["--envs", "pendulum", "--budget", *TINY, "--work", work, "--results", results])
    dest = t2.budget_dir(results, "cpu", "pendulum")
    assert sorted(os.listdir(dest)) == [
        "budget.json", "budget.png", "config.json", "metrics.csv", "summary.json", "timing.json"
    ]  # fmt: skip
    report = json.loads(_read(os.path.join(dest, "budget.json")))
    assert report["chosen"] == 300 and report["reached"]
    rows = read_metrics(os.path.join(dest, "metrics.csv"))
    assert {r["variant"] for r in rows} == {"td3"} and max(r["step"] for r in rows) == 400
    assert report == t2.choose_budget(rows, (0, 1), plan.budget, "pendulum")
    assert t2.load_results(results, "cpu") == {}  # the budget piece is not a row


def test_a_measured_budget_gives_the_row_its_steps_and_its_calibrated_band():
    budget = t2.Budget(floor=1000.0, chosen=300_000, td3_roughness=0.2)
    plan = t2.EnvPlan("hopper", "paper", 3, {"eval_every": 2_500}, budget=budget)
    rho_min, rho_max = t2.presets.calibrated_thresholds(0.2)
    assert plan.row_changes() == {
        "eval_every": 2_500, "total_steps": 300_000, "rho_min": rho_min, "rho_max": rho_max
    }  # fmt: skip
    assert plan.budget_changes() == {"eval_every": 2_500, "total_steps": 300_000}
    with pytest.raises(ValueError, match="chosen and td3_roughness together"):
        t2.Budget(floor=1.0, chosen=200_000)


@pytest.mark.e2e
def test_a_row_with_td3_from_its_budget_piece_takes_td3s_first_steps_from_it(tmp_path, monkeypatch):
    budget = t2.Budget(floor=-5000.0, candidates=(300, 400), chosen=300, td3_roughness=0.1)
    plan = t2.EnvPlan(
        "pendulum", "paper", seeds=2, groups=t2._ONE_EACH, budget=budget, td3_from_budget=True
    )
    monkeypatch.setitem(t2.SCALES["cpu"], "pendulum", plan)
    work, results = str(tmp_path / "work"), str(tmp_path / "results")
    common = [*TINY, "--work", work, "--results", results]
    t2.main(["--envs", "pendulum", "--budget", *common])
    t2.main(["--envs", "pendulum", "--groups", "std3_c_fix", *common])
    budget_rows = read_metrics(
        os.path.join(t2.budget_dir(results, "cpu", "pendulum"), "metrics.csv")
    )
    loaded = t2.load_results(results, "cpu")["pendulum"]
    assert loaded["variants"] == ["td3", "std3_c_fix"] and loaded["total_steps"] == 300
    td3 = [r for r in loaded["rows"] if r["variant"] == "td3"]
    assert td3 == [r for r in budget_rows if r["step"] <= 300] and len(td3) < len(budget_rows)
    group = RunDir(os.path.join(results, "cpu", "pendulum", "std3_c_fix")).read_spec()
    assert list(group.variant_names) == ["std3_c_fix"] and group.config.total_steps == 300
    report = json.loads(_read(os.path.join(results, "table2.json")))["envs"]["pendulum"]
    assert report["td3_from_budget"] and set(report["relative"]["performance"]) == {
        "td3", "std3_c_fix"
    }  # fmt: skip
    assert "¶ pendulum: TD3's row is its budget piece's" in _read(
        os.path.join(results, "table2.md")
    )
    # A budget piece trained with another config than the row's cannot be TD3's row.
    first = t2._read_group(os.path.join(results, "cpu", "pendulum"), "std3_c_fix")
    other = dict(first, config=first["config"].replace(gamma=0.5))
    with pytest.raises(ValueError, match="another config"):
        t2._budget_as_td3_group(os.path.join(results, "cpu", "pendulum"), plan, other)


def test_a_cell_agrees_with_the_papers_within_twice_the_standard_error_of_the_difference():
    ours = {"td3": (0.0, 10.0), "std3_c_lin": (-10.0, 3.0), "std3_s_lin": (5.0, 3.0)}
    paper = {"td3": (0.0, 5.0), "std3_c_lin": (-14.0, 2.0), "std3_s_lin": (0.0, 2.0)}
    cells = t2.agreement(ours, paper, seeds=3)
    bound = 2 * (3.0**2 / 3 + 2.0**2 / 5) ** 0.5  # 3.97
    assert set(cells) == {"std3_c_lin", "std3_s_lin"}  # TD3's cells are 0 by definition
    assert cells["std3_c_lin"] == {
        "difference": 4.0,
        "bound": pytest.approx(bound),
        "agrees": False,
    }
    assert cells["std3_s_lin"]["difference"] == 5.0 and not cells["std3_s_lin"]["agrees"]
    assert t2.agreement(ours, paper, seeds=1)["std3_c_lin"]["agrees"]  # 2·√(9 + 0.8) = 6.26
