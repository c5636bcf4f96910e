"""benchmarks/roofline.py: the FLOP count from the shapes, and one tiny measurement."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import _common, roofline
from std3_jax import trainer
from std3_jax.config import TrainConfig
from std3_jax.variants import make_hyperparams

TINY = TrainConfig(
    env="pendulum",
    batch_size=8,
    actor_hidden=(16, 12),
    critic_hidden=(16, 12),
    warmup_steps=50,
    eval_every=20,
    total_steps=70,
    normalize_obs=False,
    normalize_reward=False,
)


def test_mlp_matmuls_of_one_layer_by_hand():
    # 3 → 4 on 5 rows: forward x·W (5×3·3×4), weight gradient xᵀ·δ (3×5·5×4), and the input
    # gradient δ·Wᵀ (5×4·4×3) only when the input needs one.
    assert roofline.mlp_matmuls([3, 4], 5, True, True, False) == [(5, 3, 4), (3, 5, 4)]
    assert roofline.mlp_matmuls([3, 4], 5, True, True, True) == [(5, 3, 4), (3, 5, 4), (5, 4, 3)]
    assert roofline.flops([(5, 3, 4)]) == 2 * 5 * 3 * 4


def test_std3_update_needs_the_actor_on_twice_the_rows():
    td3 = roofline.flops(roofline.update_matmuls(TINY, 3, 1, "td3"))
    std3 = roofline.flops(roofline.update_matmuls(TINY, 3, 1, "std3_c_fix"))
    actor_pass = roofline.flops(roofline.mlp_matmuls([3, 16, 12, 1], 8, True, True, False))
    assert std3 - td3 == actor_pass
    # the reward penalty is TD3's update: no μ(s_{t+1}) pass
    assert roofline.flops(roofline.update_matmuls(TINY, 3, 1, "td3_reward_penalty")) == td3


def test_square_matmul_rounds_the_cube_root_of_half_the_flops():
    assert roofline.square_matmul(2 * 654**3) == (654, 654, 654)
    # 0.559 GFLOP, TD3's block at batch 100: the cube root of 0.2795e9 is 653.8.
    assert roofline.square_matmul(0.559e9) == (654, 654, 654)
    assert roofline.square_matmul(1.0) == (1, 1, 1)


def test_interleaved_times_s_threads_donated_state_and_times_every_round():
    step = jax.jit(lambda x: x + 1.0, donate_argnums=0)
    plain = jax.jit(lambda x: x * 2.0)
    times = roofline.interleaved_times_s(
        [(step, (jnp.zeros(3),), lambda o, _: (o,)), (plain, (jnp.ones(3),), None)], rounds=4
    )
    assert [len(t) for t in times] == [4, 4]
    assert all(0.0 < t < 1.0 for program in times for t in program)


def test_paired_fraction_is_the_median_of_the_rounds_ratios():
    # Round by round the limit's time over the update's: 0.8, 0.9, 0.5 (a disturbed update).
    paired = roofline.paired_fraction([0.8, 1.8, 0.5], [1.0, 2.0, 1.0])
    assert paired == {"median": 0.8, "min": 0.5, "max": 0.9}
    # A round at half the machine's speed doubles both of its times, not their ratio.
    assert roofline.paired_fraction([0.4, 0.8], [0.5, 1.0]) == {
        "median": 0.8,
        "min": 0.8,
        "max": 0.8,
    }
    with pytest.raises(ValueError):
        roofline.paired_fraction([0.5, 0.6], [1.0])


@pytest.mark.parametrize("variant", ["td3", "std3_c_fix"])
def test_dataflow_program_runs_every_matmul_the_update_needs(variant):
    # The paper's 400×300 networks at batch 100: XLA's count for one block is the matmuls'
    # FLOPs, less the few dots with one output or one inner column, which XLA turns into
    # elementwise work and counts once per product (0.03 %). A loss linear in a network's
    # output would let XLA drop that network's forward pass (4 % for TD3's Q₁(s, μ(s))).
    config = TrainConfig(env="pendulum", batch_size=100, normalize_obs=False)
    useful = roofline.flops(roofline.update_matmuls(config, 3, 1, variant))
    fn, args = roofline.dataflow_program(config, 3, 1, variant, blocks=1)
    counted = roofline._xla_flops(fn, *args)
    assert 0.999 * useful <= counted <= useful
    assert fn(*args).shape == (3,)


def test_update_program_with_a_run_axis_trains_the_same_run():
    # The vmapped program (the CLI's) and the one without a run axis (`make_train`'s) are
    # timed as the same update: they compute it to float rounding (XLA may order a sum
    # differently with a run axis), and the same count of steps.
    config = _common.for_variant(TINY, "std3_c_fix")
    setup = trainer.make_setup(config)
    hparams = make_hyperparams(config, "std3_c_fix")
    state = jax.jit(lambda k: trainer.init(setup, k, hparams))(jax.random.PRNGKey(3))
    runs = jax.tree.map(lambda x: jnp.copy(x)[None], state)
    alone = roofline.update_program(setup, blocks=3, run_axis=False)(state)
    batched = roofline.update_program(setup, blocks=3, run_axis=True)(runs)
    assert int(alone.actor_steps) == 3 and batched.actor_steps.shape == (1,)
    for x, y in zip(jax.tree.leaves(alone), jax.tree.leaves(batched), strict=True):
        assert y.shape == (1, *x.shape) and y.dtype == x.dtype
        if jnp.issubdtype(x.dtype, jnp.floating):
            np.testing.assert_allclose(x, y[0], rtol=1e-4, atol=1e-6)
        else:
            np.testing.assert_array_equal(x, y[0])


def test_tiny_measurement_counts_no_more_than_xla():
    variant = "std3_c_fix"
    row = roofline.measure(TINY, variant, blocks=2, rounds=2)
    # XLA counts every FLOP the compiled updates do; the matmuls they need are among them.
    assert row["useful_flops"] <= row["xla_flops"]
    assert row["useful_flops"] == roofline.flops(roofline.update_matmuls(TINY, 3, 1, variant))
    assert row["limit_gflops"] > 0 and row["update_fraction"] > 0 and row["env_step_ms"] > 0
    # Every program timed in each round; the paired reading from the same calls.
    times = row["round_times_s"]
    names = ("update", "limit", "chunk", "dataflow", "update_vmapped")
    assert [len(times[name]) for name in names] == [2] * 5
    assert row["dataflow_gflops"] > 0 and row["update_fraction_of_dataflow"] > 0
    blocks_ms = min(times["update_vmapped"]) / 2 * 1e3
    assert row["vmapped_update_block_ms"] == pytest.approx(blocks_ms, abs=5e-4)
    assert row["vmapped_update_fraction"] > 0
    paired = row["update_fraction_paired"]
    assert paired == roofline.paired_fraction(times["limit"], times["update"])
    assert paired["min"] <= paired["median"] <= paired["max"]
    # Adding the optimizer's time to the matmuls' can only lower the limit.
    assert 0 < row["limit_with_optimizer_gflops"] < row["limit_gflops"]
    assert row["update_fraction_with_optimizer"] > row["update_fraction"]
    n = row["square_n"]
    assert roofline.square_matmul(row["useful_flops"]) == (n, n, n)
    limit, square = row["limit_gflops"], row["square_gflops"]
    assert square > 0.005
    # The fraction is computed before the two rates are rounded to 0.01 GFLOP/s.
    low, high = (limit - 0.005) / (square + 0.005), (limit + 0.005) / (square - 0.005)
    assert low - 5e-4 <= row["limit_fraction_of_square"] <= high + 5e-4
