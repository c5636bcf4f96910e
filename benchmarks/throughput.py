"""Training throughput of the jitted trainer: env-steps/s and gradient updates/s.

For td3, std3_s_fix and std3_c_fix at 1, 2 and 4 vmapped seeds on pendulum with the
paper's networks (400×300), batch 100 and buffer 2e5. Prints one JSON document.

    python benchmarks/throughput.py [--steps 2000] [--seeds 1,2,4]
"""

from __future__ import annotations

import argparse
import json
import time

import jax

from std3_jax.config import TrainConfig
from std3_jax.machine import machine_info
from std3_jax.trainer import make_train
from std3_jax.variants import make_hyperparams, stack


def measure(config: TrainConfig, variant: str, num_seeds: int, repeats: int) -> dict:
    config = config.replace(use_smoothing=variant != "td3")  # TD3 compiled without R_smooth
    trainer = make_train(config)
    hparams = stack([make_hyperparams(config, variant)] * num_seeds)
    keys = jax.random.split(jax.random.PRNGKey(0), num_seeds)
    state = jax.block_until_ready(jax.jit(jax.vmap(trainer.init))(keys, hparams))
    t0 = time.perf_counter()
    chunk = jax.jit(jax.vmap(trainer.train_chunk), donate_argnums=0).lower(state).compile()
    compile_s = time.perf_counter() - t0
    state, _ = jax.block_until_ready(chunk(state))  # warm
    t0 = time.perf_counter()
    for _ in range(repeats):
        state, _ = chunk(state)
    jax.block_until_ready(state)
    elapsed = time.perf_counter() - t0
    env_steps = repeats * config.eval_every * num_seeds
    return {
        "variant": variant,
        "seeds": num_seeds,
        "env_steps_per_s": round(env_steps / elapsed, 1),
        "critic_updates_per_s": round(env_steps / elapsed, 1),
        "actor_updates_per_s": round(env_steps / config.policy_delay / elapsed, 1),
        "compile_s": round(compile_s, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=1000, help="env steps per timed chunk")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seeds", default="1,2,4")
    parser.add_argument("--variants", default="td3,std3_s_fix,std3_c_fix")
    args = parser.parse_args()
    config = TrainConfig(
        env="pendulum",
        total_steps=10_000 + args.steps * (args.repeats + 1),
        warmup_steps=10_000,
        eval_every=args.steps,
    )
    results = [
        measure(config, variant, int(n), args.repeats)
        for n in args.seeds.split(",")
        for variant in args.variants.split(",")
    ]
    by_key = {(r["variant"], r["seeds"]): r for r in results}
    for r in results:
        base = by_key.get(("td3", r["seeds"]))
        if base:
            r["overhead_vs_td3_pct"] = round(
                100 * (base["env_steps_per_s"] / r["env_steps_per_s"] - 1), 1
            )
    print(
        json.dumps(
            {
                "machine": machine_info(),
                "config": {
                    "env": "pendulum",
                    "hidden": [400, 300],
                    "batch": 100,
                    "buffer": 200_000,
                },
                "results": results,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
