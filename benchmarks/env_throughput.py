"""Env-steps/s per environment, physics backend and number of vmapped envs.

For every (env, backend, num_envs) this builds `envs.make(env, backend=backend)`, jits
`vmap(reset)` and a `lax.scan` of `steps` vmapped `step`s (uniform random actions inside
the env's action box, precomputed), compiles ahead of time (reported as `compile_s`, not
counted in the throughput), then times at least `repeats` executions (and at least 0.5 s
of them) and reports the best one as env-steps/s. Results go to stdout as JSON; progress
goes to stderr.

    python -m benchmarks.env_throughput                       # everything (slow on CPU)
    python -m benchmarks.env_throughput --envs hopper,ant --backends generalized,mjx
    python benchmarks/env_throughput.py ...                   # the same

It runs on one XLA device without the persistent compilation cache (so `compile_s` is a
compile).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import std3_jax_envs as envs
from std3_jax.provenance import machine_info
from std3_jax_envs.brax_envs import BACKENDS, DEFAULT_BACKENDS, RESCALED_IN_STEP

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/env_throughput.py`: this folder is sys.path[0]
    import _common

BRAX_NAMES = (*envs.registry.BRAX_NAMES, "inverted_pendulum_swingup")
JAX_NAMES = ("mountain_car_continuous", "pendulum")  # pure-JAX, no physics backend


def measure(
    name: str,
    backend: str | None,
    num_envs: int,
    steps: int,
    repeats: int,
    min_time_s: float = 0.5,
    seed: int = 0,
) -> dict[str, Any]:
    """Compile time and env-steps/s of `steps` vmapped steps of `num_envs` copies.

    Runs the compiled scan at least `repeats` times and until `min_time_s` has passed.
    """
    overrides = {} if backend is None else {"backend": backend}
    env = envs.make(name, **overrides)
    low, high = (jnp.asarray(b) for b in envs.action_bounds(env))
    key_reset, key_action = jax.random.split(jax.random.PRNGKey(seed))
    keys = jax.random.split(key_reset, num_envs)
    actions = jax.random.uniform(
        key_action, (steps, num_envs, env.action_size), minval=low, maxval=high
    )

    reset = jax.jit(jax.vmap(env.reset))

    def rollout(state, actions):
        def body(state, action):
            state = jax.vmap(env.step)(state, action)
            return state, state.reward

        state, rewards = jax.lax.scan(body, state, actions)
        return state, rewards.sum()  # the state is returned, so no step is dead code

    start = time.perf_counter()
    reset_compiled = reset.lower(keys).compile()
    state = reset_compiled(keys)
    jax.block_until_ready(state)
    reset_compile_s = time.perf_counter() - start
    timing = _common.time_jitted(
        jax.jit(rollout),
        (state, actions),
        repeats=repeats,
        min_time_s=min_time_s,
        next_args=lambda out, args: (out[0], args[1]),  # go on from the last state
    )
    _, total = timing.output
    return {
        "env": name,
        "backend": backend or "jax",
        "num_envs": num_envs,
        "steps": steps,
        "runs": len(timing.times_s),
        "steps_per_s": num_envs * steps / timing.best_s,
        "best_s": timing.best_s,
        "median_s": timing.median_s,
        "compile_s": timing.compile_s,
        "reset_compile_s": reset_compile_s,
        "finite": bool(np.isfinite(np.asarray(total))),
    }


def _initial_q(name: str, env: Any) -> np.ndarray:
    q0 = np.array(env.sys.init_q)
    if name == "inverted_pendulum_swingup":
        q0[1] = np.pi  # it starts hanging
    return q0


def final_positions(name: str, backend: str, seconds: float = 1.0) -> np.ndarray:
    """Joint positions q after `seconds` of simulated time under the constant action 0.5,
    starting at rest from the model's initial pose (no reset noise)."""
    env = envs.make(name, backend=backend).unwrapped
    steps = int(round(seconds / float(env.dt)))
    action = 0.5 * jnp.ones(env.action_size)
    q0 = jnp.asarray(_initial_q(name, env))

    def run(key):
        state = env.reset(key)
        state = state.replace(pipeline_state=env.pipeline_init(q0, jnp.zeros(env.sys.qd_size())))
        state = jax.lax.fori_loop(0, steps, lambda _, s: env.step(s, action), state)
        return state.pipeline_state.q

    return np.asarray(jax.jit(run)(jax.random.PRNGKey(0)))


def mujoco_final_positions(name: str, seconds: float = 1.0) -> np.ndarray:
    """The same experiment as `final_positions` in MuJoCo itself (the C library, `mj_step`)
    on the env's own MJCF model with its own solver options and timestep, in float64."""
    import mujoco

    env = envs.make(name, backend="generalized").unwrapped
    model = env.sys.mj_model
    data = mujoco.MjData(model)
    data.qpos[:] = _initial_q(name, env)
    data.qvel[:] = 0.0
    action = np.full(model.nu, 0.5)
    if name in RESCALED_IN_STEP or name == "inverted_pendulum_swingup":
        low, high = model.actuator_ctrlrange.T  # the env maps [-1, 1] onto ctrl_range
        action = low + (action + 1.0) * 0.5 * (high - low)
    data.ctrl[:] = action
    for _ in range(int(round(seconds / model.opt.timestep))):
        mujoco.mj_step(model, data)
    return np.array(data.qpos)


def agreement_with_mujoco(name: str, backends: list[str], seconds: float) -> dict[str, float | str]:
    """Per backend, ||q_T − q_T(MuJoCo)|| / ||q_T(MuJoCo) − q_0||: how far each Brax
    pipeline's motion is from MuJoCo's own (`mujoco_final_positions`) after `seconds` of the
    same open-loop action. mjx is MuJoCo's JAX port, but Brax runs some tasks on it with
    fewer solver iterations (ant: 1), so it is measured like the others.

    A rough indicator only: keep `seconds` short, since joint limits, rail ends and
    contacts (handled differently by each pipeline) soon make the motions diverge.
    """
    reference = mujoco_final_positions(name, seconds)
    q0 = _initial_q(name, envs.make(name, backend="generalized").unwrapped)
    scale = max(float(np.linalg.norm(reference - q0)), 1e-3)
    out: dict[str, float | str] = {}
    for backend in backends:
        try:
            q = final_positions(name, backend, seconds)
            out[backend] = float(np.linalg.norm(q - reference) / scale)
        except Exception as err:  # noqa: BLE001
            out[backend] = f"{type(err).__name__}: {err}"[:200]
        jax.clear_caches()
    return out


def fastest(results: list[dict[str, Any]]) -> dict[str, dict[str, str]]:
    """Per env and num_envs, the backend with the most env-steps/s."""
    best: dict[str, dict[str, tuple[float, str]]] = {}
    for row in results:
        if "steps_per_s" not in row:
            continue
        per_env = best.setdefault(row["env"], {})
        key = str(row["num_envs"])
        if key not in per_env or row["steps_per_s"] > per_env[key][0]:
            per_env[key] = (row["steps_per_s"], row["backend"])
    return {env: {n: b for n, (_, b) in per_n.items()} for env, per_n in best.items()}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=_common.split_names, default=list(BRAX_NAMES + JAX_NAMES))
    parser.add_argument("--backends", type=_common.split_names, default=list(BACKENDS))
    parser.add_argument(
        "--num-envs", type=lambda s: [int(x) for x in _common.split_names(s)], default=[1, 64]
    )
    parser.add_argument("--steps", type=int, default=200, help="steps per jitted scan")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs; the best is kept")
    parser.add_argument(
        "--max-run-s",
        type=float,
        default=2.0,
        help="shorten the scan for batches whose 1-env rate predicts longer runs than this",
    )
    parser.add_argument(
        "--agreement",
        action="store_true",
        help="report each backend's distance from MuJoCo's own motion (mj_step) instead of timing",
    )
    parser.add_argument("--agreement-seconds", type=float, default=0.25)
    parser.add_argument("--out", default=None, help="also write the JSON to this file")
    args = parser.parse_args(argv)
    unknown = [b for b in args.backends if b not in BACKENDS]
    if unknown:
        parser.error(f"unknown backends {unknown}; valid: {BACKENDS}")

    results: list[dict[str, Any]] = []
    for name in [] if args.agreement else args.envs:  # --agreement: no timing
        backends = args.backends if name in BRAX_NAMES else [None]
        for backend in backends:
            steps_per_s_1 = None
            for num_envs in sorted(args.num_envs):
                label = f"{name} / {backend or 'jax'} / {num_envs} envs"
                steps = args.steps
                if steps_per_s_1 is not None:
                    # Very slow combinations (e.g. pusher on mjx, ~40 steps/s): keep one
                    # batched run near `max_run_s` if the cost grew linearly with num_envs.
                    steps = int(np.clip(args.max_run_s * steps_per_s_1 / num_envs, 10, steps))
                try:
                    row = measure(name, backend, num_envs, steps, args.repeats)
                    if num_envs == 1:
                        steps_per_s_1 = row["steps_per_s"]
                    print(
                        f"{label}: {row['steps_per_s']:,.0f} steps/s, "
                        f"compile {row['compile_s']:.1f} s",
                        file=sys.stderr,
                        flush=True,
                    )
                except Exception as err:  # noqa: BLE001 - a backend may not support an env
                    row = {
                        "env": name,
                        "backend": backend or "jax",
                        "num_envs": num_envs,
                        "error": f"{type(err).__name__}: {err}"[:500],
                    }
                    print(f"{label}: FAILED {row['error']}", file=sys.stderr, flush=True)
                results.append(row)
                jax.clear_caches()
                if args.out:  # keep partial results if the run is cut short
                    _common.write_json(_report(args, results), args.out)

    agreement: dict[str, Any] = {}
    if args.agreement:
        for name in args.envs:
            if name in BRAX_NAMES and name != "swimmer":  # swimmer: generalized only
                agreement[name] = agreement_with_mujoco(name, args.backends, args.agreement_seconds)
                print(f"{name} vs MuJoCo: {agreement[name]}", file=sys.stderr, flush=True)
    report = _report(args, results)
    if agreement:
        report["agreement_with_mujoco"] = agreement
    _common.emit_json(report, args.out)
    return report


def _report(args: argparse.Namespace, results: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "machine": machine_info(),
        "config": {
            "steps": args.steps,
            "repeats": args.repeats,
            "num_envs": args.num_envs,
            "max_run_s": args.max_run_s,
        },
        "results": results,
        "fastest": fastest(results),
        "current_defaults": {k: v for k, v in DEFAULT_BACKENDS.items() if k in args.envs},
    }


if __name__ == "__main__":
    # Here, not in `main`: a caller of `main(argv)` has set up its own process.
    _common.setup_process(host_devices=1, compilation_cache=False)
    main()
