"""A roofline for one TD3 / STD3_S / STD3_C update: how much of the matmul limit it reaches.

For each batch size and variant, on pendulum with the paper's 400×300 networks, one run on
one XLA device:

- `useful_flops`: the matmul FLOPs one update block needs, counted from the layer shapes
  (`policy_delay` critic updates and one actor update; 2·n·in·out per dense layer forward,
  the same again for each of the weight and input gradients it needs). The actor update
  needs Q₁ only, and only the input gradient of the critic.
- `xla_flops`: what XLA's cost analysis counts for the compiled critic and actor updates
  (everything they compute: elementwise work, and matmuls the update does not need).
- `limit_gflops`: the rate of a program of the same matmuls, the same shapes in the same
  order, and nothing else (`matmul_program`): the most the update could reach on this
  machine with XLA's matmuls.
- `dataflow_gflops`: the rate of the same matmuls in the update's own dataflow
  (`dataflow_program`: its networks as linear maps, their gradients by `jax.grad`, each
  matmul waiting for what it waits for in the update, nothing else), and
  `update_fraction_of_dataflow` the update's fraction of it. `matmul_program` lets XLA run
  independent matmuls at once, which the update's dependencies may not allow; this one
  reads the update's own weights and keeps its order, so it says whether the limit above
  asks the update for more than its matmuls could give.
- `square_gflops`: the rate of one square matmul of about the block's FLOPs
  (`square_matmul`, n×n by n×n), in the same kind of program: what this machine's matmuls
  reach on one large product. `limit_fraction_of_square` is the limit's share of it, the
  room a faster small-matmul kernel could still find.
- `update_gflops`: `useful_flops` / the measured time of one update block (a `lax.scan` of
  them, replayed from a filled buffer); `training_gflops`: the same FLOPs per env step
  / the measured time of `train_chunk` per env step (env step, buffer insert, sampling and
  updates). Each is also given as a fraction of the limit.
- `vmapped_update_block_ms` and `vmapped_update_fraction`: the same update blocks `vmap`ped
  over a run axis of one run, as the CLI compiles its runs (`jax.vmap(train_chunk)`). The
  figures above time one run with no run axis, as `make_train` compiles it. XLA compiles
  the two differently (with a run axis it orders some sums otherwise: the same update to
  float rounding, not bit for bit), so a change may speed up one and not the other, and
  both are timed.
- `optimizer_block_ms`: the time of the block's parameter work besides the matmuls (the
  Adam steps and the Polyak updates, `optimizer_program`), which streams every parameter
  and its two Adam moments through memory; `limit_with_optimizer_gflops` is the limit when
  that time is added to the matmuls', and `update_fraction_with_optimizer` the update's
  fraction of it: what is left is the rest of the elementwise work (activations, losses,
  target noise, sampling).

Prints one JSON document.

The programs are timed in turn, `--rounds` times (`interleaved_times_s`: the update, then
the matmul program, the training chunk, the optimizer, the square matmul, the dataflow
program and the vmapped update), and each figure above is from each program's best time.
`update_fraction_paired` is the other reading of `update_fraction`: the limit's time over
the update's round by round (the two are timed next to each other), its median and range
over the rounds (`paired_fraction`). A slow drift of the machine cancels in it; a disturbed
call lowers its round's ratio, where the best times leave it out. `round_times_s` keeps
every timed call.

    python -m benchmarks.roofline [--batch-sizes 100,256] [--blocks 200] [--rounds 7]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import optax

from std3_jax import trainer
from std3_jax.config import TrainConfig
from std3_jax.provenance import machine_info
from std3_jax.variants import VARIANTS as ALL_VARIANTS
from std3_jax.variants import make_hyperparams, parse_variants, uses_smoothing

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/roofline.py`: this folder is sys.path[0]
    import _common

VARIANTS = ("td3", "std3_s_fix", "std3_c_fix")

# One matmul: (rows, inner, cols), 2·rows·inner·cols FLOPs.
Matmul = tuple[int, int, int]


def mlp_matmuls(
    sizes: Sequence[int], rows: int, forward: bool, weight_grads: bool, input_grads: bool
) -> list[Matmul]:
    """The matmuls of an MLP with layer widths `sizes` (input first) on `rows` rows: the
    forward pass, and the backward pass's weight and input gradients (the first layer's
    input gradient only if `input_grads`, i.e. the input itself needs a gradient)."""
    layers = list(zip(sizes[:-1], sizes[1:]))
    out: list[Matmul] = []
    if forward:
        out += [(rows, n_in, n_out) for n_in, n_out in layers]
    if not (weight_grads or input_grads):
        return out
    for i, (n_in, n_out) in reversed(list(enumerate(layers))):
        if weight_grads:
            out.append((n_in, rows, n_out))  # xᵀ · δ
        if i > 0 or input_grads:
            out.append((rows, n_out, n_in))  # δ · Wᵀ
    return out


def update_matmuls(config: TrainConfig, obs_size: int, action_size: int, variant: str):
    """The matmuls one update block needs: `policy_delay` critic updates, one actor update."""
    batch = config.batch_size
    actor = [obs_size, *config.actor_hidden, action_size]
    critic = [obs_size + action_size, *config.critic_hidden, 1]
    critic_update = (
        mlp_matmuls(actor, batch, True, False, False)  # μ'(s') of the target actor
        + 2 * mlp_matmuls(critic, batch, True, False, False)  # Q'₁, Q'₂
        + 2 * mlp_matmuls(critic, batch, True, True, False)  # Q₁, Q₂ and their gradients
    )
    # μ(s_t), and μ(s_{t+1}) where the variant has a smoothing term (STD3)
    actor_rows = 2 * batch if uses_smoothing(parse_variants(variant)) else batch
    actor_update = mlp_matmuls(actor, actor_rows, True, True, False) + mlp_matmuls(
        critic, batch, True, False, True
    )  # Q₁(s, μ(s)) only, its gradient with respect to the action
    return config.policy_delay * critic_update + actor_update


def flops(matmuls: Sequence[Matmul]) -> int:
    return sum(2 * m * k * n for m, k, n in matmuls)


def square_matmul(total_flops: float) -> Matmul:
    """The square matmul (n, n, n) of about `total_flops`: n is the cube root of
    `total_flops` / 2, rounded."""
    n = max(1, round((total_flops / 2) ** (1 / 3)))
    return (n, n, n)


def matmul_program(matmuls: Sequence[Matmul], blocks: int):
    """A jitted program of `blocks` × the matmuls, each on its own operands, chained
    through a scalar so that XLA keeps every one in the loop (the smaller operand is
    nudged by the carry); returns (fn, args)."""
    key = jax.random.PRNGKey(0)
    operands = []
    for i, (m, k, n) in enumerate(matmuls):
        a_key, b_key = jax.random.split(jax.random.fold_in(key, i))
        operands.append((jax.random.normal(a_key, (m, k)), jax.random.normal(b_key, (k, n))))

    def block(carry: jax.Array, _: None) -> tuple[jax.Array, None]:
        total = carry
        for a, b in operands:
            if a.size <= b.size:
                a = a + carry * 1e-30
            else:
                b = b + carry * 1e-30
            total = total + jnp.dot(a, b)[0, 0]
        return total, None

    fn = jax.jit(lambda c: jax.lax.scan(block, c, None, length=blocks)[0])
    return fn, (jnp.float32(0.0),)


def dataflow_program(
    config: TrainConfig, obs_size: int, action_size: int, variant: str, blocks: int
):
    """A jitted program of `blocks` × the matmuls of `update_matmuls` in the update block's
    own dataflow: its networks as bias-free linear maps (the twin critics one `vmap`, as in
    `TwinCritic`), their gradients by `jax.grad`, and nothing else of the update (no
    activations, optimiser, sampling or target noise). `matmul_program` gives every matmul
    its own operands, so XLA may run the independent ones at once; here a matmul waits for
    what it waits for in the update: each critic update for the critic of the one before,
    the actor's Q₁(s, μ(s)) for the last critic, the next block's targets for the actor
    update. The chains start from the batches nudged by a scalar carried for each set of
    parameters (critic, actor, targets); a gradient's first entry feeds it, so that XLA
    keeps every matmul. Each loss is quadratic in its network's outputs and weighs them by
    the batch's rewards: a linear map's input gradient does not need its forward pass
    where the loss is linear, and a constant gradient XLA could fold into its matmul.
    Returns (fn, args)."""
    smoothing = uses_smoothing(parse_variants(variant))
    rows = config.batch_size
    actor_sizes = [obs_size, *config.actor_hidden, action_size]
    critic_sizes = [obs_size + action_size, *config.critic_hidden, 1]

    def layers(key: jax.Array, sizes: Sequence[int], lead: tuple[int, ...]) -> list[jax.Array]:
        shapes = list(zip(sizes[:-1], sizes[1:]))
        keys = jax.random.split(key, len(shapes))
        return [
            jax.random.normal(k, (*lead, n_in, n_out)) / n_in**0.5
            for k, (n_in, n_out) in zip(keys, shapes, strict=True)
        ]

    def chain(weights: Sequence[jax.Array], x: jax.Array) -> jax.Array:
        for w in weights:
            x = x @ w
        return x

    def twin(weights: Sequence[jax.Array], x: jax.Array) -> jax.Array:  # [rows, 2]
        return jax.vmap(chain, in_axes=(0, None), out_axes=-1)(weights, x)[..., 0, :]

    keys = jax.random.split(jax.random.PRNGKey(0), 5 + config.policy_delay)
    actor, target_actor = layers(keys[0], actor_sizes, ()), layers(keys[1], actor_sizes, ())
    critic, target_critic = layers(keys[2], critic_sizes, (2,)), layers(keys[3], critic_sizes, (2,))
    q1 = [jnp.copy(w[0]) for w in critic]  # Q₁'s own arrays: no slice inside the program

    def batch(key: jax.Array) -> tuple[jax.Array, ...]:
        k = jax.random.split(key, 4)
        return (
            jax.random.normal(k[0], (rows, obs_size)),
            jax.random.normal(k[1], (rows, action_size)),
            jax.random.normal(k[2], (rows, obs_size)),
            jax.random.normal(k[3], (rows,)),
        )

    batches = [batch(k) for k in keys[4:]]

    def first_entries(grads: Sequence[jax.Array]) -> jax.Array:
        return sum(g[(0,) * g.ndim] for g in grads)

    def critic_loss(weights: Sequence[jax.Array], inputs: jax.Array, target: jax.Array):
        return jnp.sum(jnp.square(twin(weights, inputs) - target[:, None]))

    def block(carry: jax.Array, _: None) -> tuple[jax.Array, None]:
        critic_v, actor_v, target_v = carry[0], carry[1], carry[2]
        for obs, action, next_obs, reward in batches[: config.policy_delay]:
            next_obs = next_obs + target_v * 1e-30
            next_action = chain(target_actor, next_obs)
            next_q = jnp.min(twin(target_critic, jnp.concatenate([next_obs, next_action], -1)), -1)
            target = jax.lax.stop_gradient(reward + next_q)
            inputs = jnp.concatenate([obs, action], -1) + critic_v * 1e-30
            critic_v = critic_v + first_entries(jax.grad(critic_loss)(critic, inputs, target))
        obs, _, next_obs, reward = batches[-1]
        actor_in = (jnp.concatenate([obs, next_obs]) if smoothing else obs) + actor_v * 1e-30
        critic_obs = obs + critic_v * 1e-30

        def actor_loss(weights: Sequence[jax.Array]) -> jax.Array:
            both = chain(weights, actor_in)
            action = both[:rows]
            q = chain(q1, jnp.concatenate([critic_obs, action], -1))[:, 0]
            loss = -jnp.sum(reward * jnp.square(q))
            if smoothing:
                loss = loss + jnp.sum(reward[:, None] * jnp.square(action - both[rows:]))
            return loss

        actor_v = actor_v + first_entries(jax.grad(actor_loss)(actor))
        target_v = target_v + critic_v + actor_v  # the Polyak updates read both
        return jnp.stack([critic_v, actor_v, target_v]), None

    fn = jax.jit(lambda c: jax.lax.scan(block, c, None, length=blocks)[0])
    return fn, (jnp.zeros(3, jnp.float32),)


def optimizer_program(setup: trainer.TrainSetup, state: trainer.TrainState, blocks: int):
    """A jitted program of `blocks` × the parameter work of one update block besides its
    matmuls: `policy_delay` Adam steps on the twin critics, one on the actor, and the two
    Polyak updates of the targets, with the trainer's own optax transformations (each a
    pass over every parameter, bound by memory, not by FLOPs). The gradient is a stand-in
    (1e−3 × the parameters); returns (fn, args), `fn` donating its argument."""
    tau = jnp.copy(state.hparams.tau)  # its own buffer: the update program donates the state

    def adam_step(optimizer, params, opt_state):
        grads = jax.tree.map(lambda p: 1e-3 * p, params)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state

    def block(carry, _: None):
        critic, critic_opt, actor, actor_opt, target_actor, target_critic = carry
        for _ in range(setup.config.policy_delay):
            critic, critic_opt = adam_step(setup.critic_optimizer, critic, critic_opt)
        actor, actor_opt = adam_step(setup.actor_optimizer, actor, actor_opt)
        target_actor = optax.incremental_update(actor, target_actor, tau)
        target_critic = optax.incremental_update(critic, target_critic, tau)
        return (critic, critic_opt, actor, actor_opt, target_actor, target_critic), None

    carry = jax.tree.map(
        jnp.copy,
        (
            state.critic_params,
            state.critic_opt_state,
            state.actor_params,
            state.actor_opt_state,
            state.target_actor_params,
            state.target_critic_params,
        ),
    )
    fn = jax.jit(lambda c: jax.lax.scan(block, c, None, length=blocks)[0], donate_argnums=0)
    return fn, (carry,)


Program = tuple[Any, tuple[Any, ...], Callable[[Any, tuple[Any, ...]], tuple[Any, ...]] | None]


def interleaved_times_s(programs: Sequence[Program], rounds: int) -> list[list[float]]:
    """Each jitted `(fn, args, next_args)`'s wall time in each of `rounds` rounds, compile and
    a warm-up call excluded, timed in turn within each round (A, B, C, A, B, C, …), so that
    a burst of load on a shared machine slows every program alike instead of one, and
    programs timed next to each other in a round can be compared round by round.
    `next_args(output, args)` gives a program's next arguments (required where it donates
    them). Returns [program][round]."""
    compiled, states = [], []
    times: list[list[float]] = [[] for _ in programs]
    for fn, args, _ in programs:
        compiled.append(fn.lower(*args).compile())
        states.append((jax.block_until_ready(compiled[-1](*args)), args))
    for _ in range(rounds):
        for i, (_, _, next_args) in enumerate(programs):
            output, args = states[i]
            args = next_args(output, args) if next_args is not None else args
            start = time.perf_counter()
            output = jax.block_until_ready(compiled[i](*args))
            times[i].append(time.perf_counter() - start)
            states[i] = (output, args)
    return times


def paired_fraction(limit_s: Sequence[float], update_s: Sequence[float]) -> dict[str, float]:
    """The update's fraction of the limit round by round (the limit's time over the
    update's, the same FLOPs in each), from programs timed next to each other: its median
    and range over the rounds. A slow drift of the machine (minutes) moves both times of a
    round alike and cancels in their ratio, where the best of each may come from different
    minutes; a call disturbed on its own lowers its round's ratio."""
    ratios = sorted(limit / update for limit, update in zip(limit_s, update_s, strict=True))
    return {
        "median": round(statistics.median(ratios), 3),
        "min": round(ratios[0], 3),
        "max": round(ratios[-1], 3),
    }


def update_program(setup: trainer.TrainSetup, blocks: int, run_axis: bool) -> Callable:
    """`blocks` update blocks replayed from the state's buffer (a `lax.scan`, state donated).
    With `run_axis`, vmapped over a leading run axis as the CLI compiles its runs
    (`jax.vmap(train_chunk)`): the program a user's run trains with, where the other is
    one run as the library's `make_train` compiles it."""

    def update_blocks(state: trainer.TrainState) -> trainer.TrainState:
        def block(s: trainer.TrainState, _: None) -> tuple[trainer.TrainState, None]:
            return trainer.update_block(setup, s, collect=False)[0], None

        return jax.lax.scan(block, state, None, length=blocks)[0]

    return jax.jit(jax.vmap(update_blocks) if run_axis else update_blocks, donate_argnums=0)


def _xla_flops(fn: Any, *args: Any) -> float:
    """FLOPs of the compiled `fn(*args)` by XLA's cost analysis."""
    cost = jax.jit(fn).lower(*args).compile().cost_analysis()
    return float((cost[0] if isinstance(cost, list) else cost)["flops"])


def measure(config: TrainConfig, variant: str, blocks: int, rounds: int) -> dict[str, Any]:
    config = _common.for_variant(config, variant)
    setup = trainer.make_setup(config)
    info = setup.info
    needed = update_matmuls(config, info.observation_size, info.action_size, variant)
    useful = flops(needed)
    state = jax.jit(lambda k: trainer.init(setup, k, make_hyperparams(config, variant)))(
        jax.random.PRNGKey(0)
    )
    state = jax.block_until_ready(state)

    def actor_part(s: trainer.TrainState) -> trainer.TrainState:
        batch = trainer.sample_batch(setup, s, s.key)
        return trainer.actor_update(setup, s, batch, jnp.float32(0.2), s.key)[0]

    # XLA's cost analysis counts a loop's body once, so each update is counted on its own.
    critic_flops = _xla_flops(lambda s: trainer.update_critic(setup, s)[0], state)
    xla_flops = config.policy_delay * critic_flops + _xla_flops(actor_part, state)

    scanned = update_program(setup, blocks, run_axis=False)
    vmapped = update_program(setup, blocks, run_axis=True)
    chunk = jax.jit(lambda s: trainer.train_chunk(setup, s)[0], donate_argnums=0)
    program, args = matmul_program(needed, blocks)
    dataflow, dataflow_args = dataflow_program(
        config, info.observation_size, info.action_size, variant, blocks
    )
    square = square_matmul(useful)
    square_program, square_args = matmul_program([square], blocks)
    optimizer, optimizer_args = optimizer_program(setup, state, blocks)
    # The chunk starts from its own copy of the state: the update program donates its one.
    chunk_state = jax.tree.map(jnp.copy, state)
    runs_state = jax.tree.map(lambda x: jnp.copy(x)[None], state)
    # The limit is timed right after the update in each round, for `paired_fraction`.
    programs = {
        "update": (scanned, (state,), lambda o, _: (o,)),
        "limit": (program, args, None),
        "chunk": (chunk, (chunk_state,), lambda o, _: (o,)),
        "optimizer": (optimizer, optimizer_args, lambda o, _: (o,)),
        "square": (square_program, square_args, None),
        "dataflow": (dataflow, dataflow_args, None),
        "update_vmapped": (vmapped, (runs_state,), lambda o, _: (o,)),
    }
    times = dict(zip(programs, interleaved_times_s(list(programs.values()), rounds)))
    best = {name: min(t) for name, t in times.items()}
    update_s = best["update"] / blocks
    step_s = best["chunk"] / config.eval_every  # per env step = per critic update
    limit_s, optimizer_s = best["limit"], best["optimizer"]
    limit_rate = useful * blocks / limit_s
    square_rate = flops([square]) * blocks / best["square"]
    dataflow_rate = useful * blocks / best["dataflow"]

    update_rate = useful / update_s
    vmapped_s = best["update_vmapped"] / blocks
    training_rate = useful / config.policy_delay / step_s
    with_optimizer_rate = useful * blocks / (limit_s + optimizer_s)
    return {
        "variant": variant,
        "batch_size": config.batch_size,
        "useful_flops": useful,
        "xla_flops": int(xla_flops),
        "limit_gflops": round(limit_rate / 1e9, 2),
        "square_n": square[0],
        "square_gflops": round(square_rate / 1e9, 2),
        "limit_fraction_of_square": round(limit_rate / square_rate, 3),
        "update_gflops": round(update_rate / 1e9, 2),
        "update_fraction": round(update_rate / limit_rate, 3),
        "update_fraction_paired": paired_fraction(times["limit"], times["update"]),
        "vmapped_update_block_ms": round(vmapped_s * 1e3, 3),
        "vmapped_update_fraction": round(useful / vmapped_s / limit_rate, 3),
        "dataflow_gflops": round(dataflow_rate / 1e9, 2),
        "update_fraction_of_dataflow": round(update_rate / dataflow_rate, 3),
        "training_gflops": round(training_rate / 1e9, 2),
        "training_fraction": round(training_rate / limit_rate, 3),
        "optimizer_block_ms": round(optimizer_s / blocks * 1e3, 3),
        "limit_with_optimizer_gflops": round(with_optimizer_rate / 1e9, 2),
        "update_fraction_with_optimizer": round(update_rate / with_optimizer_rate, 3),
        "update_block_ms": round(update_s * 1e3, 3),
        "env_step_ms": round(step_s * 1e3, 3),
        "round_times_s": times,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-sizes", default="100,256")
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--blocks", type=int, default=200, help="update blocks per timed call")
    parser.add_argument(
        "--rounds", type=int, default=7, help="timed calls of each program, interleaved"
    )
    parser.add_argument("--eval-every", type=int, default=1000, help="env steps per chunk")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    batch_sizes = _common.choose_counts(parser, args.batch_sizes, "--batch-sizes")
    variants = _common.choose_names(parser, args.variants, list(ALL_VARIANTS), "--variants")
    _common.setup_process(host_devices=1, compilation_cache=False)
    rows = []
    for batch_size in batch_sizes:
        config = TrainConfig(
            env="pendulum",
            batch_size=batch_size,
            warmup_steps=1000,
            eval_every=args.eval_every,
            total_steps=1000 + args.eval_every,
            normalize_obs=False,
            normalize_reward=False,
        )
        for variant in variants:
            rows.append(measure(config, variant, args.blocks, args.rounds))
            print(rows[-1], flush=True)
    _common.emit_json({"benchmark": "roofline", "machine": machine_info(), "rows": rows}, args.out)


if __name__ == "__main__":
    main()
