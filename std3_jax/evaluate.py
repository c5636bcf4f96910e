"""`python -m std3_jax.evaluate RUN_DIR [--variant V] [--seed S] [--episodes N] [--render PATH]`.

Loads one trained policy from a run directory (any machine, any device count), drives N
deterministic episodes of the run's env and prints per episode and pooled: the return
(on the highway the performance without r_S), the reward per step R̃, the roughness ρ̄ of
eq. (3) and s̃, all on the executed actions. `--render PATH` writes the first episode:
a Brax HTML viewer (`brax.io.html`) for the Brax envs, an animated GIF for the highway,
and a PNG of the action trace for the classic envs.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

MAX_EPISODES = 10_000
EPISODE_KEY = 12_345  # the episodes' PRNG seed: not one the training evaluations used


def build_parser() -> argparse.ArgumentParser:
    from std3_jax.train import OneLineParser

    parser = OneLineParser(
        prog="python -m std3_jax.evaluate",
        description="Drive deterministic episodes of a trained policy and report its return "
        "and roughness.",
    )
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (--out of train)")
    parser.add_argument(
        "--variant",
        default=None,
        help="the variant, or a sweep point's label (default: the only one)",
    )
    parser.add_argument("--seed", type=int, default=None, help="which seed (default: the first)")
    parser.add_argument("--episodes", type=int, default=5, help="episodes (default 5)")
    parser.add_argument(
        "--render",
        default=None,
        metavar="PATH",
        help="write the first episode: .html (Brax envs), .gif (highway) or .png (classic)",
    )
    return parser


def render_kind(env_name: str) -> str:
    """'gif' (highway), 'html' (Brax physics) or 'png' (the classic envs)."""
    from std3_jax_envs.registry import get_spec

    if env_name.startswith("highway"):
        return "gif"
    return "html" if get_spec(env_name).backends else "png"


def rollout(env: Any, policy: Any, key: Any, length: int) -> tuple[Any, Any]:
    """One episode: the stacked states (up to the first done) and executed actions."""
    import jax
    import jax.numpy as jnp

    def step(state: Any, _: None) -> tuple[Any, tuple[Any, Any]]:
        requested = policy(state.obs)
        nxt = env.step(state, requested)
        return nxt, (nxt, nxt.info.get("executed_action", requested))

    start = env.reset(key)
    _, (states, actions) = jax.jit(lambda s: jax.lax.scan(step, s, None, length=length))(start)
    done = jnp.asarray(states.done)
    steps = int(jnp.argmax(done > 0)) + 1 if bool(jnp.any(done > 0)) else length
    return jax.tree.map(lambda x: x[:steps], states), actions[:steps]


def check_render_path(path: str, env_name: str) -> str:
    """The render kind of `env_name`, if `path` has its suffix (else a ConfigError)."""
    from std3_jax.errors import ConfigError

    kind = render_kind(env_name)
    if not path.strip():
        raise ConfigError(f"--render must be a non-empty path (a .{kind} file for {env_name})")
    if not path.endswith(f".{kind}"):
        raise ConfigError(f"--render for {env_name} writes a .{kind} file, got {path!r}")
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise ConfigError(f"--render {path} is a directory; give a file name in it")
    if not os.path.isdir(folder):
        raise ConfigError(f"--render {path}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"--render {path}: the folder {folder} is not writable")
    return kind


def render(path: str, env_name: str, env: Any, states: Any, actions: Any) -> None:
    """Write the episode to `path` in the env's format (`render_kind`)."""
    import jax
    import numpy as np

    kind = check_render_path(path, env_name)
    if kind == "gif":
        from std3_jax_envs.highway.render import render_episode_gif

        render_episode_gif(env.unwrapped, states.pipeline_state, path, every=2)
    elif kind == "html":
        from brax.io import html

        n = int(np.asarray(states.done).shape[0])
        frames = [jax.tree.map(lambda x, t=t: x[t], states.pipeline_state) for t in range(n)]
        with open(path, "w") as f:
            f.write(html.render(env.sys, frames))
    else:
        from std3_jax.plots import write_action_traces

        actions = np.asarray(actions)
        traces = {f"a[{i}]": actions[:, i] for i in range(actions.shape[1])}
        write_action_traces(path, traces, env_name, "executed action (env units)")


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exit_:  # --help, or a one-line argparse error
        return int(exit_.code or 0)
    from std3_jax.errors import ConfigError, Std3Error

    try:
        if not 1 <= args.episodes <= MAX_EPISODES:
            raise ConfigError(
                f"--episodes must be in [1, {MAX_EPISODES}] (they run at once, side by side), "
                f"got {args.episodes}"
            )
        return _main(args)
    except Std3Error as err:
        print(f"error: {err}", file=sys.stderr)
        return err.exit_code


def _main(args: argparse.Namespace) -> int:
    import jax
    import numpy as np

    from std3_jax import roughness, runtime
    from std3_jax.episodes import make_episode_runner
    from std3_jax.policy import choose_run, load_policy
    from std3_jax.rundir import RunDir
    from std3_jax.trainer import make_env

    runtime.use_xla_cpu_flags()  # the XLA:CPU options training's evaluations compiled with
    runtime.enable_compilation_cache()
    spec = RunDir(args.run_dir).read_spec()
    runtime.start_devices()  # a backend that cannot start is one line, before any compile
    variant, seed = choose_run(spec, args.variant, args.seed)
    config = spec.config
    if args.render is not None:
        check_render_path(args.render, config.env)  # before anything compiles
    policy = load_policy(args.run_dir, variant, seed)
    env, info = make_env(config)
    recorded = (spec.env.get("observation_size"), len(spec.env.get("action_low", [])))
    built = (info.observation_size, int(np.asarray(info.action_low).size))
    if recorded != built:
        from std3_jax.errors import RunDirError

        raise RunDirError(
            f"{args.run_dir}: its policy takes {recorded[0]} observations and gives "
            f"{recorded[1]} actions, but the env {config.env!r} has {built[0]} and "
            f"{built[1]}; config.json names another env than the one it was trained on"
        )
    weights = roughness.env_weights(config.roughness_norm, info.action_low, info.action_high)
    run = make_episode_runner(env, policy, info.episode_length, weights)
    keys = jax.random.split(jax.random.PRNGKey(EPISODE_KEY), args.episodes)
    episodes = jax.device_get(jax.jit(jax.vmap(run))(keys))
    print(f"{config.env}: {variant}, seed {seed}, {args.episodes} deterministic episodes")
    print(f"{'episode':>8} {'steps':>6} {'return':>12} {'R/step':>10} {'roughness':>11} {'s~':>11}")
    columns = ("episode_return", "reward_per_step", "roughness", "smoothness")
    for i in range(args.episodes):
        values = [float(getattr(episodes, c)[i]) for c in columns]
        print(
            f"{i:>8} {int(episodes.length[i]):>6} {values[0]:>12.2f} {values[1]:>10.4f} "
            f"{values[2]:>11.5f} {values[3]:>11.5f}"
        )
    names = ("return", "R/step", "roughness", "s~")
    pooled = [np.asarray(getattr(episodes, c)) for c in columns]
    print(
        "pooled: "
        + " | ".join(f"{n} {x.mean():.5g} ± {x.std():.2g}" for n, x in zip(names, pooled))
    )
    if args.render is not None:
        states, actions = rollout(env, policy, keys[0], info.episode_length)
        render(args.render, config.env, env, states, actions)
        print(f"rendered episode 0 to {args.render}")
    return 0


if __name__ == "__main__":
    from std3_jax import runtime

    runtime.exit_process(main())
