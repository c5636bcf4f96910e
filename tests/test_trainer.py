"""The trainer: shapes, one compile for variants and λ values, vmapped = alone bit for bit,
TD3 ≡ STD3 at λ = 0, pure evaluation, the adaptive-λ wiring, make_train_fn = the host loop,
resume and extension bit for bit."""

import json
import os
import shutil

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _suite import TINY

from std3_jax import experiment, load_policy, schedules, trainer
from std3_jax.errors import ConfigError
from std3_jax.rundir import RunDir
from std3_jax.trainer import make_train, make_train_fn
from std3_jax.variants import SCHEDULE_ADAPTIVE, VARIANTS, make_hyperparams, stack


def _leaves(tree, i):
    return jax.tree.leaves(jax.tree.map(lambda x: x[i], tree))


def test_shapes_and_one_trace_for_variants_and_weights():
    train = make_train(TINY)
    traces = {"round": 0}

    def counted_round(state):
        traces["round"] += 1
        return train.train_round(state)

    # Three variants and three λ values of one variant: six runs, one program.
    hps = [make_hyperparams(TINY, v) for v in ("td3", "std3_s_fix", "std3_c_adapt")]
    hps += [make_hyperparams(TINY.replace(fix_weight=w), "std3_c_fix") for w in (0.1, 0.5, 2.0)]
    keys = jax.random.split(jax.random.PRNGKey(0), 6)
    state = jax.jit(jax.vmap(train.init))(keys, stack(hps))
    round_fn = jax.jit(jax.vmap(counted_round))
    for _ in range(2):
        state, metrics = round_fn(state)
    assert traces["round"] == 1  # six runs, two rounds: one trace, one compile
    chex.assert_shape(metrics.train.critic_loss, (6,))
    assert int(state.env_steps[0]) == 700
    assert int(state.critic_steps[0]) == 200 and int(state.actor_steps[0]) == 100
    evals = metrics.eval
    chex.assert_shape(evals.episode_returns, (6, 2))
    chex.assert_shape(evals.actions, (6, 200, 1))
    assert np.all(np.abs(evals.actions) <= 2.0)  # env units: pendulum torque in [-2, 2]
    assert np.all(np.isfinite(evals.episode_return))
    # Each run logs its own λ_s: td3 0, s_fix the config's 0.2, the swept c_fix weights.
    weights = np.asarray(metrics.train.smoothing_weight)
    np.testing.assert_allclose(weights[[0, 1, 3, 4, 5]], [0, 0.2, 0.1, 0.5, 2], rtol=1e-6)


def test_the_seven_variants_share_one_compile_of_the_training_chunk():
    train = make_train(TINY)
    traces = {"chunk": 0}

    def counted_chunk(state):
        traces["chunk"] += 1
        return train.train_chunk(state)

    names = [n for n, v in VARIANTS.items() if v.algorithm == "td3" and not v.reward_penalty]
    assert len(names) == 7
    chunk_fn = jax.jit(jax.vmap(counted_chunk))
    keys = jax.random.split(jax.random.PRNGKey(0), 7)
    init = jax.jit(jax.vmap(train.init))
    for config in (TINY, TINY.replace(fix_weight=0.5, lin_max_weight=1.0, rho_max=0.5)):
        state = init(keys, stack([make_hyperparams(config, v) for v in names]))
        for _ in range(2):
            state, metrics = chunk_fn(state)
    # Seven variants, two sets of their hyperparameters, two chunks each: one trace, so one
    # compiled program; the variants differ only in traced leaves.
    assert traces["chunk"] == 1
    chex.assert_shape(metrics.critic_loss, (7,))
    weights = np.asarray(metrics.smoothing_weight)
    assert weights[names.index("td3")] == 0.0
    np.testing.assert_allclose(weights[names.index("std3_c_fix")], 0.5)


def test_std3_with_zero_weight_equals_td3():
    train = make_train(TINY)
    td3 = make_hyperparams(TINY, "td3")
    c_fix = make_hyperparams(TINY.replace(fix_weight=0.0), "std3_c_fix")
    s_fix = make_hyperparams(TINY.replace(fix_weight=0.2), "std3_s_fix")
    keys = jnp.stack([jax.random.PRNGKey(3)] * 3)
    state = jax.jit(jax.vmap(train.init))(keys, stack([td3, c_fix, s_fix]))
    state, _ = jax.jit(jax.vmap(train.train_chunk))(state)
    for a, b, c in zip(*(_leaves(state.actor_params, i) for i in range(3))):
        np.testing.assert_array_equal(a, b)  # λ = 0: exactly TD3
        assert not np.array_equal(a, c)  # λ > 0 changes the actor


def test_evaluate_leaves_the_training_state_untouched():
    train = make_train(TINY)
    state = jax.jit(train.init)(jax.random.PRNGKey(0), make_hyperparams(TINY, "std3_c_adapt"))
    before = jax.tree.map(np.asarray, state)
    evals = jax.jit(train.evaluate)(state, jax.random.PRNGKey(7))
    again = jax.jit(train.evaluate)(state, jax.random.PRNGKey(7))
    for a, b in zip(jax.tree.leaves(before), jax.tree.leaves(state)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(evals.episode_returns, again.episode_returns)
    other = jax.jit(train.evaluate)(state, jax.random.PRNGKey(8))
    assert not np.array_equal(evals.episode_returns, other.episode_returns)  # key is used


@pytest.mark.parametrize(
    "rho_min, rho_max, factor", [(1e3, 2e3, 0.5), (0.0, 1e-9, 2.0), (0.0, 1e3, 1.0)]
)
def test_adaptive_weight_follows_the_roughness_estimate(rho_min, rho_max, factor):
    """Rough policy above ρ_M: λ doubles; below ρ_m: halves; inside the band: stays."""
    config = TINY.replace(rho_min=rho_min, rho_max=rho_max, adapt_init_weight=0.01)
    train = make_train(config)
    state = jax.jit(train.init)(jax.random.PRNGKey(0), make_hyperparams(config, "std3_c_adapt"))
    assert int(state.hparams.schedule) == SCHEDULE_ADAPTIVE
    state, metrics = jax.jit(train.train_round)(state)
    np.testing.assert_allclose(state.smoothing.adaptive_weight, 0.01 * factor, rtol=1e-6)
    np.testing.assert_allclose(metrics.eval.smoothing_weight, 0.01)  # λ_k in force before
    expected = schedules.adaptive_step(
        0.01, metrics.eval.roughness, lam_min=1e-6, lam_max=1.0, rho_min=rho_min,
        rho_max=rho_max,
    )  # fmt: skip
    np.testing.assert_array_equal(state.smoothing.adaptive_weight, expected)
    # The next chunk's actor updates use the new λ_k.
    _, chunk = jax.jit(train.train_chunk)(state)
    np.testing.assert_allclose(chunk.smoothing_weight, 0.01 * factor, rtol=1e-6)


def test_make_train_fn_equals_the_host_loop(tmp_path):
    """Same runs, same numbers to float32 rounding: one whole-run scan on one device is a
    different XLA program from the host loop's sharded, chunked one, so the last bits of
    the returns may differ (measured: ≤ 3e-7 relative)."""
    out = str(tmp_path / "loop")
    experiment.run(
        experiment.prepare(TINY, "std3_c_adapt", 2, out), progress=False, make_plots=False
    )
    rows = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    train = jax.jit(jax.vmap(make_train_fn(TINY)))
    hparams = stack([make_hyperparams(TINY, "std3_c_adapt")] * 2)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in (0, 1)])
    final, metrics = train(keys, hparams)
    for seed in (0, 1):
        mine = [r for r in rows if r["seed"] == seed]
        np.testing.assert_allclose(
            [r["eval_return"] for r in mine], metrics.eval.episode_return[seed], rtol=1e-5
        )
        np.testing.assert_allclose(
            [r["eval_roughness"] for r in mine], metrics.eval.roughness[seed], rtol=1e-4
        )
        np.testing.assert_allclose(
            [r["smoothing_weight"] for r in mine], metrics.eval.smoothing_weight[seed], rtol=1e-6
        )
    np.testing.assert_array_equal(final.env_steps, [700, 700])


def _run(tmp_path, name, variants, seeds, config=TINY, exact=False, first_seed=0):
    out = os.path.join(tmp_path, name)
    experiment.run(
        experiment.prepare(config, variants, seeds, out, exact=exact, first_seed=first_seed),
        progress=False,
        make_plots=False,
    )
    return out, experiment.read_metrics(os.path.join(out, "metrics.csv"))


def test_run_alone_and_an_added_seed_equal_their_runs_in_a_vmapped_set(tmp_path):
    # exact: a run alone is padded to a run axis of two per device, like the two-seed set.
    set_dir, together = _run(tmp_path, "set", "std3_c_lin", 2, exact=True)
    obs = jnp.array([0.3, -0.9, 1.7])
    # seed 0 alone, and seed 1 added to the experiment later with first_seed
    for seed in (0, 1):
        alone_dir, alone = _run(
            tmp_path, f"seed{seed}", "std3_c_lin", 1, exact=True, first_seed=seed
        )
        spec = RunDir(alone_dir).read_spec()
        assert spec.exact  # recorded, so a resume keeps the layout
        assert spec.seeds == (seed,)
        mine = [r for r in together if r["variant"] == "std3_c_lin" and r["seed"] == seed]
        assert [r["seed"] for r in alone] == [seed, seed] and len(mine) == 2
        for a, b in zip(alone, mine):
            for key in experiment.METRIC_COLUMNS:
                assert a[key] == b[key], key  # bit for bit, every metric
        np.testing.assert_array_equal(  # load_policy's default: the run's first seed
            load_policy(alone_dir, "std3_c_lin")(obs), load_policy(set_dir, "std3_c_lin", seed)(obs)
        )
    first = {r["seed"]: r["eval_return"] for r in together if r["step"] == together[0]["step"]}
    assert first[0] != first[1]  # two seeds, two runs


def test_outputs_and_policy(tmp_path):
    out = os.path.join(tmp_path, "full")
    result = experiment.run(experiment.prepare(TINY, "td3,std3_c_fix", 1, out), progress=False)
    for name in (
        "config.json",
        "metrics.csv",
        "summary.json",
        "learning_curves.png",
        "roughness.png",
        "smoothing_weight.png",
        "actions.png",
    ):
        assert os.path.exists(os.path.join(out, name)), name
    assert os.path.isdir(os.path.join(out, "checkpoints"))
    with open(os.path.join(out, "metrics.csv")) as f:
        header = f.readline().strip().split(",")
    assert header[:8] == list(experiment.METRIC_COLUMNS[:8])
    td3, c_fix = result["variants"]["td3"], result["variants"]["std3_c_fix"]
    expected = 100 * (c_fix["roughness_mean"] - td3["roughness_mean"]) / td3["roughness_mean"]
    assert c_fix["roughness_change_pct"] == pytest.approx(expected)
    with open(os.path.join(out, "config.json")) as f:
        meta = json.load(f)
    assert meta["schema_version"] == 1 and meta["config"]["total_steps"] == TINY.total_steps
    policy = jax.jit(load_policy(out, "std3_c_fix", 0))
    actions = policy(jnp.ones((7, 3)))
    chex.assert_shape(actions, (7, 1))
    assert np.all(np.abs(np.asarray(actions)) <= 2.0)
    with pytest.raises(ConfigError, match=r"no seed 5 in the run; its seeds are \[0\]"):
        load_policy(out, "std3_c_fix", 5)


def test_resume_continues_from_checkpoint(tmp_path):
    out = os.path.join(tmp_path, "resume")
    _, full = _run(tmp_path, "uninterrupted", "std3_c_lin", 1)
    experiment.run(
        experiment.prepare(TINY, "std3_c_lin", 1, out),
        progress=False,
        make_plots=False,
        max_chunks=1,
    )
    assert len(experiment.read_metrics(os.path.join(out, "metrics.csv"))) == 1
    experiment.run(experiment.prepare_resume(out), progress=False, make_plots=False)
    resumed = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    assert [r["step"] for r in resumed] == [600, 700]
    assert resumed == full  # resuming reproduces the uninterrupted run bit for bit


def test_extending_a_finished_run_equals_training_to_the_new_total(tmp_path):
    """td3, fix and adapt do not depend on total_steps, so 700 then +200 = 900 at once."""
    variants = "td3,std3_s_fix,std3_c_adapt"
    _, straight = _run(tmp_path, "straight", variants, 1, TINY.replace(total_steps=900))
    out, _ = _run(tmp_path, "extended", variants, 1)
    experiment.run(experiment.prepare_resume(out, 900), progress=False, make_plots=False)
    extended = experiment.read_metrics(os.path.join(out, "metrics.csv"))
    assert [r["step"] for r in extended if r["variant"] == "td3"] == [600, 700, 800, 900]
    assert extended == straight
    with open(os.path.join(out, "config.json")) as f:
        assert json.load(f)["config"]["total_steps"] == 900
    with open(os.path.join(out, "summary.json")) as f:
        assert json.load(f)["protocol"]["total_steps"] == 900


def test_trainer_functions_are_module_level_and_pure():
    setup = trainer.make_setup(TINY)
    state = jax.jit(lambda k, h: trainer.init(setup, k, h))(
        jax.random.PRNGKey(0), make_hyperparams(TINY, "std3_s_fix")
    )
    batch = trainer.sample_batch(setup, state, jax.random.PRNGKey(1))
    chex.assert_shape(batch.obs, (TINY.batch_size, 3))
    assert np.all(np.abs(batch.obs) <= TINY.obs_clip)  # normalised and clipped
    new_state, loss, q = trainer.critic_update(setup, state, batch, jax.random.PRNGKey(2))
    assert int(new_state.critic_steps) == 1 and np.isfinite(loss) and np.isfinite(q)
    weight = jnp.float32(0.2)
    new_state, loss, parts = trainer.actor_update(
        setup, state, batch, weight, jax.random.PRNGKey(3)
    )
    assert int(new_state.actor_steps) == 1
    np.testing.assert_allclose(loss, -parts.q_value + 0.2 * parts.smoothness_penalty, rtol=1e-5)
    # Polyak: θ' ← τ θ + (1 − τ) θ' for the actor target.
    leaf = lambda tree: jax.tree.leaves(tree)[0]  # noqa: E731
    np.testing.assert_allclose(
        leaf(new_state.target_actor_params),
        TINY.tau * leaf(new_state.actor_params) + (1 - TINY.tau) * leaf(state.target_actor_params),
        rtol=1e-5,
        atol=1e-7,
    )


def test_how_often_a_run_is_evaluated_does_not_change_how_it_trains(tmp_path):
    """Evaluation draws from its own key stream (`trainer.evaluation_key`): runs that differ
    only in `eval_every` hold the same parameters at a step both reach, bit for bit, and
    evaluate there to the same numbers (same key at the same step)."""
    variants = "td3,std3_c_lin"  # λ of fix and lin does not depend on k_e (adapt's does)
    coarse_dir, coarse = _run(
        tmp_path, "coarse", variants, 1, TINY.replace(eval_every=200), exact=True
    )
    fine_dir, fine = _run(tmp_path, "fine", variants, 1, TINY, exact=True)
    assert sorted({r["step"] for r in fine}) == [600, 700]
    assert [r["step"] for r in coarse] == [700, 700]
    coarse_tree = RunDir(coarse_dir).load_policy_tree()
    fine_tree = RunDir(fine_dir).load_policy_tree()
    for a, b in zip(jax.tree.leaves(coarse_tree), jax.tree.leaves(fine_tree), strict=True):
        np.testing.assert_array_equal(a, b)
    last_fine = [r for r in fine if r["step"] == 700]
    for a, b in zip(coarse, last_fine, strict=True):
        for key in ("eval_return", "eval_roughness", "eval_reward_per_step", "smoothing_weight"):
            assert a[key] == b[key], key


def test_the_evaluation_key_depends_on_the_run_key_and_the_step_alone():
    train = make_train(TINY)
    state = jax.jit(train.init)(jax.random.PRNGKey(3), make_hyperparams(TINY, "td3"))
    key = trainer.evaluation_key(state)
    # The training stream moves on at every step; the evaluation key does not follow it.
    moved = state.replace(key=jax.random.PRNGKey(99))
    np.testing.assert_array_equal(trainer.evaluation_key(moved), key)
    later = state.replace(env_steps=state.env_steps + 100)
    assert not np.array_equal(trainer.evaluation_key(later), key)
    other = jax.jit(train.init)(jax.random.PRNGKey(4), make_hyperparams(TINY, "td3"))
    assert not np.array_equal(trainer.evaluation_key(other), key)


def test_a_run_of_the_old_evaluation_stream_opens_but_does_not_resume(tmp_path, td3_run):
    out = str(tmp_path / "old")
    shutil.copytree(td3_run, out)  # TINY's td3 × 1 seed (conftest.py)
    obs = jnp.array([0.3, -0.9, 1.7])
    action = load_policy(out, "td3")(obs)
    path = os.path.join(out, "config.json")
    with open(path) as f:
        meta = json.load(f)
    assert meta["eval_stream"] == 2
    del meta["eval_stream"]  # as std3-jax 0.1 wrote it
    with open(path, "w") as f:
        json.dump(meta, f)
    assert RunDir(out).read_spec().eval_stream == 1
    np.testing.assert_array_equal(load_policy(out, "td3")(obs), action)  # still opens
    with pytest.raises(experiment.RunDirError, match=r"std3-jax 0\.1.*eval_stream 1"):
        experiment.prepare_resume(out, total_steps=900)
    with open(path) as f:
        assert "eval_stream" not in json.load(f)  # refused before anything changed


def test_td3s_first_steps_of_a_longer_run_are_the_run_at_the_shorter_budget():
    # A locomotion row takes TD3's rows from its budget piece, trained to the largest
    # candidate budget: TD3 reads no schedule, so its first N steps are the run at N.
    short, long = TINY.replace(total_steps=700), TINY.replace(total_steps=900)
    keys = jnp.stack([jax.random.PRNGKey(5), jax.random.PRNGKey(6)])
    results = []
    for config in (short, long):
        train = make_train(config)
        state = jax.jit(jax.vmap(train.init))(keys, stack([make_hyperparams(config, "td3")] * 2))
        round_ = jax.jit(jax.vmap(train.train_round))
        metrics = []
        for _ in range(short.num_chunks):
            state, m = round_(state)
            metrics.append(m.eval)
        results.append((state.actor_params, state.critic_params, metrics))
    for a, b in zip(jax.tree.leaves(results[0]), jax.tree.leaves(results[1])):
        np.testing.assert_array_equal(a, b)
