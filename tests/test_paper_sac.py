"""benchmarks/paper_sac.py: the committed results/sac.md recomputes from the committed raw
files, and each env trains Table 2's CPU config of that env with SAC's defaults."""

import os

from _suite import REPO

from benchmarks import paper_sac, paper_table2


def test_the_committed_sac_table_recomputes_from_the_committed_metrics():
    results = os.path.join(REPO, "results")
    text, report = paper_sac.build_table(results)
    with open(os.path.join(results, "sac.md")) as f:
        assert f.read() == text
    assert "pendulum" in report["envs"]  # trained; the swing-up may still be pending


def test_each_env_trains_table2s_cpu_config_on_sac():
    for env in paper_sac.ENVS:
        config = paper_sac.env_config(env)
        plan = paper_table2.SCALES["cpu"][env]
        assert config.algorithm == "sac" and config.policy_delay == 1
        for key, value in plan.changes.items():
            assert getattr(config, key) == value, key
