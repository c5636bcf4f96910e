"""The optional terms through the trainer's functions: the reward penalty stored by
`env_step`, the CAPS spatial term in `actor_update`, which parameters each update moves,
and the ConfigErrors of the `use_*` switches."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from std3_jax import trainer
from std3_jax.config import TrainConfig
from std3_jax.errors import ConfigError
from std3_jax.variants import make_hyperparams

BASE = TrainConfig(
    env="pendulum",
    total_steps=9,
    warmup_steps=5,
    eval_every=4,
    eval_episodes=1,
    episode_length=3,
    batch_size=4,
    buffer_size=32,
    actor_hidden=(4,),
    critic_hidden=(4,),
)


_SETUPS = {}


def _init(config, hp, seed=0):
    """(setup, state after the warm-up): one setup and one init compile per set of static
    fields, the traced ones come from `hp`."""
    static = tuple(sorted(config.static_fields().items()))
    if static not in _SETUPS:
        setup = trainer.make_setup(config)
        _SETUPS[static] = setup, jax.jit(lambda key, hp: trainer.init(setup, key, hp))
    setup, init = _SETUPS[static]
    return setup, init(jax.random.PRNGKey(seed), hp)


def _rho_norm_pendulum(a_prev, a):
    """ρ_norm of two agent-unit torques: env units 2a, P = Δa⁻² = 1/16."""
    return (2.0 * a_prev - 2.0 * a) ** 2 / 16.0


# --- reward penalty ---------------------------------------------------------------------


def test_env_step_stores_the_penalised_reward():
    w = 0.5
    on = BASE.replace(use_reward_penalty=True, reward_penalty_weight=w)
    setup_on, state = _init(on, make_hyperparams(on, "td3_reward_penalty"))
    setup_off = _init(BASE, make_hyperparams(BASE, "td3"))[0]
    step_on = jax.jit(lambda s, a: trainer.env_step(setup_on, s, a))
    step_off = jax.jit(lambda s, a: trainer.env_step(setup_off, s, a))
    assert int(state.env_state.info["steps"]) == 2  # 5 warm-up steps, 3-step episodes
    s_on = s_off = state
    prev = float(state.prev_action[0])
    # Episode step before each action: 2 (last), 0 (first), 1, 2 (last), 0 (first).
    firsts = [False, True, False, False, True]
    for a, first in zip([0.5, -0.5, 0.25, 1.0, -1.0], firsts):
        action = jnp.array([a], jnp.float32)
        position = int(s_on.buffer.insert_position)
        assert (int(s_on.env_state.info["steps"]) == 0) == first
        s_on, s_off = step_on(s_on, action), step_off(s_off, action)
        r_on = float(s_on.buffer.data.reward[position])
        r_off = float(s_off.buffer.data.reward[position])
        # The same env step: the env reward is what use_reward_penalty=False stores (to the
        # last bit at XLA's default level; at the suite's level 0 the buffer's copy may be
        # computed in a fusion of its own, an ulp apart).
        env_reward = float(s_off.env_state.reward)
        assert env_reward == float(s_on.env_state.reward)
        np.testing.assert_allclose(r_off, env_reward, rtol=1e-6, atol=0)
        penalty = 0.0 if first else -_rho_norm_pendulum(prev, a)
        np.testing.assert_allclose(r_on, r_off + w * penalty, rtol=1e-6, atol=1e-7)
        if not first:
            assert penalty < -1e-3  # each non-first pair has a visible penalty
        prev = a
    np.testing.assert_array_equal(s_on.prev_action, [-1.0])


def test_warmup_rewards_are_penalised_except_at_episode_starts():
    """The warm-up uses `env_step` too: its buffer rows carry the penalty, rows 0 and 3
    (first steps of the 3-step episodes) do not. With the switch off, a non-zero weight in
    the HyperParams does nothing (the term is not compiled)."""
    w = 2.0
    on = BASE.replace(use_reward_penalty=True, reward_penalty_weight=w)
    hp = make_hyperparams(on, "td3_reward_penalty")
    _, state_on = _init(on, hp)
    _, state_off = _init(BASE, hp)
    n = 5
    a = np.asarray(state_on.buffer.data.action[:n, 0], np.float64)
    np.testing.assert_array_equal(a, state_off.buffer.data.action[:n, 0])  # same actions
    r_on = np.asarray(state_on.buffer.data.reward[:n], np.float64)
    r_off = np.asarray(state_off.buffer.data.reward[:n], np.float64)
    penalty = np.zeros(n)
    for t in (1, 2, 4):
        penalty[t] = -_rho_norm_pendulum(a[t - 1], a[t])
    np.testing.assert_allclose(r_on - r_off, w * penalty, rtol=1e-5, atol=1e-6)
    assert np.all(penalty[[1, 2, 4]] < 0)


def test_reward_penalty_function():
    on = BASE.replace(use_reward_penalty=True, reward_penalty_weight=1.0)
    setup, state = _init(on, make_hyperparams(on, "td3_reward_penalty"))
    penalty = jax.jit(lambda s, a: trainer.reward_penalty(setup, s, a))
    for prev, a in [(-1.0, 1.0), (0.5, 0.25), (0.3, 0.3)]:
        s = state.replace(prev_action=jnp.array([prev]))
        np.testing.assert_allclose(
            penalty(s, jnp.array([a])), -_rho_norm_pendulum(prev, a), rtol=1e-6, atol=1e-8
        )
    np.testing.assert_allclose(
        penalty(state.replace(prev_action=jnp.array([-1.0])), jnp.ones(1)), -1.0
    )
    first = state.replace(
        prev_action=jnp.array([-1.0]),
        env_state=state.env_state.replace(
            info={**state.env_state.info, "steps": jnp.zeros_like(state.env_state.info["steps"])}
        ),
    )
    np.testing.assert_array_equal(penalty(first, jnp.ones(1)), 0.0)


# --- spatial term -----------------------------------------------------------------------

SPATIAL = BASE.replace(use_spatial=True, spatial_weight=0.5, spatial_sigma=0.3)


def _actor_step(setup):
    """Sample a batch and do one actor update, with fixed keys."""

    def step(state):
        batch = trainer.sample_batch(setup, state, jax.random.PRNGKey(11))
        return trainer.actor_update(setup, state, batch, jnp.float32(0.2), jax.random.PRNGKey(12))

    return step


def _run_leaves(tree, i):
    """The leaves of run i of a vmapped tree."""
    return [leaf[i] for leaf in jax.tree.leaves(tree)]


def test_spatial_weight_changes_the_actor_update_in_one_program():
    hp_on = make_hyperparams(SPATIAL, "std3_c_fix")
    hp_off = make_hyperparams(SPATIAL.replace(spatial_weight=0.0), "std3_c_fix")
    setup, state = _init(SPATIAL, hp_on)
    # Two runs from the same state that differ only in λ_sp.
    state = jax.tree.map(
        lambda *x: jnp.stack(x), state.replace(hparams=hp_on), state.replace(hparams=hp_off)
    )
    np.testing.assert_array_equal(state.hparams.spatial_weight, [0.5, 0.0])
    new, loss, parts = jax.jit(jax.vmap(_actor_step(setup)))(state)
    # The spatial term is computed in both runs (same key, same params) ...
    np.testing.assert_array_equal(parts.spatial_penalty[0], parts.spatial_penalty[1])
    assert float(parts.spatial_penalty[0]) > 0
    # ... weighted into the loss only where λ_sp > 0 ...
    np.testing.assert_allclose(
        loss[0] - loss[1], 0.5 * parts.spatial_penalty[0], rtol=1e-4, atol=1e-7
    )
    # ... and changes the actor step.
    leaves0, leaves1 = _run_leaves(new.actor_params, 0), _run_leaves(new.actor_params, 1)
    assert any(not np.array_equal(a, b) for a, b in zip(leaves0, leaves1))


def test_zero_spatial_weight_equals_no_spatial_term_bit_for_bit():
    hp = make_hyperparams(SPATIAL.replace(spatial_weight=0.0), "std3_c_fix")
    with_term, state = _init(SPATIAL, hp)
    without = _init(BASE, make_hyperparams(BASE, "td3"))[0]
    new_a, loss_a, parts_a = jax.jit(_actor_step(with_term))(state)
    new_b, loss_b, parts_b = jax.jit(_actor_step(without))(state)
    assert float(parts_a.spatial_penalty) > 0 and float(parts_b.spatial_penalty) == 0
    np.testing.assert_array_equal(loss_a, loss_b)
    for tree in ("actor_params", "target_actor_params", "actor_opt_state"):
        for a, b in zip(
            jax.tree.leaves(getattr(new_a, tree)), jax.tree.leaves(getattr(new_b, tree))
        ):
            np.testing.assert_array_equal(a, b, err_msg=tree)


# --- which parameters each update moves -------------------------------------------------


def test_actor_update_moves_only_the_actor_and_the_targets():
    config = BASE.replace(fix_weight=0.5)
    setup, state = _init(config, make_hyperparams(config, "std3_c_fix"))
    # Make the targets differ from the online networks so the Polyak step is visible.
    state = state.replace(
        target_critic_params=jax.tree.map(lambda x: x + 1.0, state.target_critic_params)
    )
    new, _, _ = jax.jit(_actor_step(setup))(state)
    tau = config.tau
    for a, b in zip(jax.tree.leaves(new.critic_params), jax.tree.leaves(state.critic_params)):
        np.testing.assert_array_equal(a, b)  # the critic is not trained by the actor loss
    for a, b in zip(jax.tree.leaves(new.critic_opt_state), jax.tree.leaves(state.critic_opt_state)):
        np.testing.assert_array_equal(a, b)
    assert any(
        not np.array_equal(a, b)
        for a, b in zip(jax.tree.leaves(new.actor_params), jax.tree.leaves(state.actor_params))
    )
    for new_t, old_t, online in zip(
        jax.tree.leaves(new.target_critic_params),
        jax.tree.leaves(state.target_critic_params),
        jax.tree.leaves(state.critic_params),
    ):
        np.testing.assert_allclose(new_t, tau * online + (1 - tau) * old_t, rtol=1e-6, atol=1e-6)
    assert int(new.actor_steps) == 1 and int(new.critic_steps) == int(state.critic_steps)


def test_critic_update_moves_only_the_critic():
    setup, state = _init(BASE, make_hyperparams(BASE, "std3_s_fix"))

    def step(state):
        batch = trainer.sample_batch(setup, state, jax.random.PRNGKey(1))
        return trainer.critic_update(setup, state, batch, jax.random.PRNGKey(2))[0]

    new = jax.jit(step)(state)
    for tree in ("actor_params", "target_actor_params", "target_critic_params", "actor_opt_state"):
        for a, b in zip(jax.tree.leaves(getattr(new, tree)), jax.tree.leaves(getattr(state, tree))):
            np.testing.assert_array_equal(a, b, err_msg=tree)
    assert any(
        not np.array_equal(a, b)
        for a, b in zip(jax.tree.leaves(new.critic_params), jax.tree.leaves(state.critic_params))
    )
    assert int(new.critic_steps) == 1 and int(new.actor_steps) == 0


# --- switches ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes, switch",
    [
        (dict(spatial_weight=0.1), "use_spatial"),
        (dict(reward_penalty_weight=0.1), "use_reward_penalty"),
        (dict(regularizer="contrastive", use_smoothing=False), "use_smoothing"),
    ],
)
def test_a_weight_without_its_switch_is_refused(changes, switch):
    with pytest.raises(ConfigError, match=switch):
        TrainConfig(**changes)
    with pytest.raises(ConfigError, match=switch):
        BASE.replace(**changes)
    # With the switch on, the same value is accepted.
    ok = {**changes, switch: True}
    assert TrainConfig(**ok).replace(**ok) is not None


def test_a_std3_variant_without_use_smoothing_is_refused():
    config = BASE.replace(use_smoothing=False)
    assert int(make_hyperparams(config, "td3").regularizer) == 0  # td3 is fine
    for name in ("std3_c_fix", "std3_s_lin", "std3_c_adapt"):
        with pytest.raises(ConfigError, match="use_smoothing"):
            make_hyperparams(config, name)
    # Zero weights are not an error with the switches off.
    TrainConfig(spatial_weight=0.0, reward_penalty_weight=0.0)


def test_only_the_reward_penalty_baseline_trains_with_w_S():
    on = BASE.replace(use_reward_penalty=True, reward_penalty_weight=0.3)
    for name in ("td3", "std3_s_lin", "std3_c_fix"):
        assert float(make_hyperparams(on, name).reward_penalty_weight) == 0.0
    np.testing.assert_allclose(
        make_hyperparams(on, "td3_reward_penalty").reward_penalty_weight, 0.3
    )
    with pytest.raises(ConfigError, match="td3_reward_penalty needs reward_penalty_weight > 0"):
        make_hyperparams(BASE, "td3_reward_penalty")


def test_the_switches_default_from_the_variants():
    from std3_jax.variants import parse_variants, with_default_switches

    plain = with_default_switches({}, parse_variants("td3"))
    assert plain == {"algorithm": "td3", "use_smoothing": False, "use_reward_penalty": False}
    both = with_default_switches({}, parse_variants("td3,td3_reward_penalty,std3_s_lin"))
    assert both == {"algorithm": "td3", "use_smoothing": True, "use_reward_penalty": True}
    sac = with_default_switches({"policy_delay": 3}, parse_variants("sac,ssac_s_lin"))
    assert sac == {"algorithm": "sac", "use_smoothing": True, "use_reward_penalty": False,
                   "policy_delay": 3}  # fmt: skip
    given = with_default_switches({"use_smoothing": True}, parse_variants("td3"))
    assert given["use_smoothing"] is True


def test_highway_penalty_is_the_env_reward_with_w_S_inside_its_weighted_sum():
    """App. A.4 on the highway: td3_reward_penalty with w_S on the plain env stores exactly
    the reward of the env built with that w_S (r_S in the normalised sum, not added on
    top), the same warm-up actions in both; TD3 on the w_S env trains without r_S."""
    import std3_jax_envs as envs

    w = 0.7
    envs.register(
        "highway_overtaking_w_s",
        envs.EnvSpec("std3_jax_envs.highway.scenarios:make_overtaking", 600, (("w_S", w),)),
    )
    tiny = BASE.replace(
        env="highway_overtaking", episode_length=None, warmup_steps=6, total_steps=10
    )
    on = tiny.replace(use_reward_penalty=True, reward_penalty_weight=w)
    _, penalised = _init(on, make_hyperparams(on, "td3_reward_penalty"))
    env_w_s = tiny.replace(env="highway_overtaking_w_s")
    _, reference = _init(env_w_s, make_hyperparams(env_w_s, "td3"))
    n = 6
    np.testing.assert_array_equal(
        penalised.buffer.data.action[:n], reference.buffer.data.action[:n]
    )
    r_on = np.asarray(penalised.buffer.data.reward[:n])
    np.testing.assert_allclose(r_on, reference.buffer.data.reward[:n], rtol=1e-6, atol=1e-7)
    _, td3 = _init(on, make_hyperparams(on, "td3"))  # same program, w_S = 0
    r_off = np.asarray(td3.buffer.data.reward[:n])
    assert np.any(np.abs(r_on - r_off) > 1e-3)  # w_S changes the reward (both ways: Σw grows)
