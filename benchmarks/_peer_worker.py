"""One peer's TD3 (or sbx's SAC) run on Pendulum-v1, in the peers' own venv
(benchmarks/.venv-peers, see peers.py); prints one JSON line. Imports nothing from std3-jax.

    benchmarks/.venv-peers/bin/python benchmarks/_peer_worker.py rejax --seeds 4
    benchmarks/.venv-peers/bin/python benchmarks/_peer_worker.py sb3 --torch-threads 2
    benchmarks/.venv-peers/bin/python benchmarks/_peer_worker.py sbx_sac --seed 1

The setup of `benchmarks/peers.py`: 400×300 networks, batch 100, buffer 2e5, 1 000 random
warm-up steps inside `--total-steps`, γ = 0.98, τ = 0.005, Gaussian exploration σ = 0.1 and
target noise 0.2 (clip 0.5) in [−1, 1] action units, policy delay 2, Adam 1e-3, no
normalisation, one update per env step; rejax, sbx and sb3 train seed 0.

`sbx_sac` (`benchmarks/peers_sac.py`): sbx's SAC with the same networks, batch, buffer,
warm-up, γ, τ and update ratio, Adam 1e-3 for the actor, the critics and the entropy
coefficient, which is learned from 1.0 ("auto_1.0") towards the target entropy −|A|, the
actor updated at every step (policy delay 1), seed `--seed`. Its row also has the shapes
of the Dense kernels that sbx built (`actor_kernels`, `critic_kernels`: the widths), the
SAC arguments it passed (`sac_kwargs`) and the entropy coefficient at the end.
"""

from __future__ import annotations

import argparse
import json
import time

WARMUP = 1000
STEADY_FROM = 2000  # sbx/SB3: the steady rate is timed from this step on (after compiles)


def sb3_setup() -> dict:
    """The arguments every SB3-style agent of the setup takes alike (sbx's and SB3's TD3,
    sbx's SAC); a fresh dict each time, since SB3 adds keys to its policy_kwargs."""
    return dict(
        buffer_size=200_000,
        learning_starts=WARMUP,
        batch_size=100,
        tau=0.005,
        gamma=0.98,
        train_freq=1,
        gradient_steps=1,
        policy_kwargs={"net_arch": [400, 300]},
    )


def rejax_run(seeds: int, total_steps: int) -> dict:
    import flax.linen as nn
    import jax
    import numpy as np
    from rejax import TD3 as RejaxTD3
    from rejax.networks import DeterministicPolicy, QNetwork

    class TD3(RejaxTD3):
        """rejax 0.1.3 hard-codes 64×64 networks in `create_agent`; the same agent with the
        benchmark's 400×300 ReLU networks."""

        @classmethod
        def create_agent(cls, config, env, env_params):
            config.pop("actor_kwargs", None), config.pop("critic_kwargs", None)
            space = env.action_space(env_params)
            actor = DeterministicPolicy(
                int(np.prod(space.shape)),
                (space.low, space.high),
                hidden_layer_sizes=(400, 300),
                activation=nn.relu,
            )
            critic = QNetwork(hidden_layer_sizes=(400, 300), activation=nn.relu)
            return {"actor": actor, "critic": critic}

    start = time.perf_counter()
    algo = TD3.create(
        env="Pendulum-v1",
        num_envs=1,
        buffer_size=200_000,
        fill_buffer=WARMUP,
        batch_size=100,
        learning_rate=1e-3,
        num_epochs=1,
        total_timesteps=total_steps,
        eval_freq=total_steps,
        gamma=0.98,
        polyak=0.995,
        policy_delay=2,
        exploration_noise=0.1,
        target_noise=0.2,
        target_noise_clip=0.5,
        normalize_observations=False,
    )
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    train = jax.jit(jax.vmap(TD3.train, in_axes=(None, 0)))
    compiled = train.lower(algo, keys).compile()
    compiled_at = time.perf_counter()
    _, (lengths, returns) = jax.block_until_ready(compiled(algo, keys))
    end = time.perf_counter()
    final = np.asarray(returns)[:, -1].mean(axis=-1)  # the last evaluation, per seed
    return {
        "wall_s": end - start,
        "compile_s": compiled_at - start,
        "steady_env_steps_per_s": seeds * total_steps / (end - compiled_at),
        "final_return": [round(float(r), 1) for r in final],
    }


def _steady_clock():
    """An SB3 callback that notes the time at env step STEADY_FROM (`steady_start`)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        steady_start = None

        def _on_step(self) -> bool:
            if self.num_timesteps == STEADY_FROM:
                self.steady_start = time.perf_counter()
            return True

    return Clock()


def _learn_and_evaluate(model, env, total_steps: int, start: float) -> dict:
    """Train an SB3-style `model` (created at `start`) for `total_steps` env steps, then 5
    deterministic episodes on `env`: the wall time from `start`, the steady env-steps/s
    from STEADY_FROM on, and the episodes' mean return."""
    from stable_baselines3.common.evaluation import evaluate_policy

    clock = _steady_clock()
    model.learn(total_steps, callback=clock)
    end = time.perf_counter()
    mean, _ = evaluate_policy(model, env, n_eval_episodes=5, deterministic=True)
    return {
        "wall_s": end - start,
        "compile_s": None,
        "steady_env_steps_per_s": (total_steps - STEADY_FROM) / (end - clock.steady_start),
        "final_return": [round(float(mean), 1)],
    }


def sb3_like_run(library: str, total_steps: int, torch_threads: int) -> dict:
    import gymnasium as gym
    import numpy as np
    from stable_baselines3.common.noise import NormalActionNoise

    if library == "sbx":
        from sbx import TD3
    else:
        import torch
        from stable_baselines3 import TD3

        # `peers.py --sb3-threads` picks the count: 1 is the row of every report since the
        # first, torch's own default (a thread per core) the one SB3's users get.
        torch.set_num_threads(torch_threads)

    start = time.perf_counter()
    env = gym.make("Pendulum-v1")
    model = TD3(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        **sb3_setup(),
        policy_delay=2,
        target_policy_noise=0.2,
        target_noise_clip=0.5,
        action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)),
        seed=0,
        device="cpu",
    )
    return _learn_and_evaluate(model, env, total_steps, start)


def _kernel_shapes(params) -> dict[str, list[int]]:
    """The shape of every Dense kernel in flax parameters, by its path ("Dense_0", …; a
    vmapped ensemble's kernels have its size first): the widths sbx built."""
    import jax

    return {
        "/".join(str(getattr(k, "key", k)) for k in path): list(leaf.shape)
        for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]
        if str(getattr(path[-1], "key", "")) == "kernel"
    }


def sbx_sac_run(seed: int, total_steps: int) -> dict:
    from importlib.metadata import version

    import gymnasium as gym
    import jax.numpy as jnp
    import numpy as np
    from sbx import SAC

    start = time.perf_counter()
    env = gym.make("Pendulum-v1")
    sac_kwargs = dict(
        learning_rate=1e-3,  # the actor's and, in sbx, the entropy coefficient's Adam
        qf_learning_rate=1e-3,  # the critics' (None would also mean learning_rate)
        **sb3_setup(),
        policy_delay=1,
        ent_coef="auto_1.0",
        target_entropy=-float(np.prod(env.action_space.shape)),  # −|A|, "auto"'s value
        seed=seed,
    )
    model = SAC("MlpPolicy", env, **sac_kwargs)
    actor = _kernel_shapes(model.policy.actor_state.params)
    critic = _kernel_shapes(model.policy.qf_state.params)
    result = _learn_and_evaluate(model, env, total_steps, start)
    ent_coef = model.ent_coef.apply({"params": model.ent_coef_state.params})
    return {
        **result,
        "seed": seed,
        "sbx_version": version("sbx-rl"),
        "actor_kernels": actor,
        "critic_kernels": critic,
        "final_ent_coef": round(float(jnp.asarray(ent_coef)), 4),
        "sac_kwargs": sac_kwargs,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("peer", choices=("rejax", "sbx", "sb3", "sbx_sac"))
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--total-steps", type=int, default=21_000)
    parser.add_argument(
        "--torch-threads", type=int, default=None, help="sb3: torch's intra-op threads (1)"
    )
    parser.add_argument("--seed", type=int, default=None, help="sbx_sac: the run's seed (0)")
    args = parser.parse_args()
    if args.torch_threads is not None and args.peer != "sb3":
        parser.error(f"--torch-threads is SB3's, not {args.peer}'s")
    if args.seed is not None and args.peer != "sbx_sac":
        parser.error(f"--seed is sbx_sac's; {args.peer} trains seed 0")
    torch_threads = 1 if args.torch_threads is None else args.torch_threads
    if torch_threads < 1:
        parser.error(f"--torch-threads must be >= 1, got {torch_threads}")
    if args.peer == "rejax":
        result = rejax_run(args.seeds, args.total_steps)
    elif args.peer == "sbx_sac":
        if args.seeds != 1:
            parser.error("sbx_sac trains one seed per process (--seed picks it)")
        result = sbx_sac_run(0 if args.seed is None else args.seed, args.total_steps)
    else:
        if args.seeds != 1:
            parser.error(f"{args.peer} trains one seed per process")
        result = sb3_like_run(args.peer, args.total_steps, torch_threads)
        if args.peer == "sb3":
            result["torch_threads"] = torch_threads
    result = {k: round(v, 2) if isinstance(v, float) else v for k, v in result.items()}
    print(json.dumps({"peer": args.peer, "seeds": args.seeds, **result}), flush=True)


if __name__ == "__main__":
    main()
