"""Which observation/reward normalisation should pendulum use? (issue: STD3 core, SPEC §2)

Trains td3 and std3_c_lin × N seeds under each of the four (normalize_obs, normalize_reward)
settings at the pendulum `quick` budget and prints one JSON line per setting with the
paper-protocol summary: median-seed return, pooled return and roughness, and the
std3_c_lin roughness as a fraction of TD3's.

    python -m benchmarks.normalization_pendulum --seeds 3 --out runs/norm_pendulum \
        [--total-steps 15000 --warmup-steps 5000 --eval-every 1000]

(`python benchmarks/normalization_pendulum.py ...` is the same.) It runs as
`python -m std3_jax.train` does (one XLA host device per core, persistent compilation
cache); each setting's run directory, `--out/obsX_rewY`, is overwritten.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import time

from std3_jax import experiment
from std3_jax.errors import ConfigError
from std3_jax.provenance import machine_info

if __package__:
    from benchmarks import _common
else:  # `python benchmarks/normalization_pendulum.py`: this folder is sys.path[0]
    import _common


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", default="runs/norm_pendulum")
    parser.add_argument("--total-steps", type=int, default=None)
    parser.add_argument("--warmup-steps", type=int, default=None)
    parser.add_argument("--eval-every", type=int, default=None)
    args = parser.parse_args()
    # One device, no cache: as when results_normalization_pendulum.jsonl was measured.
    _common.setup_process(host_devices=1, compilation_cache=False)
    changes = {
        k: v
        for k, v in dict(warmup_steps=args.warmup_steps, eval_every=args.eval_every).items()
        if v is not None
    }
    try:
        base = _common.build_config("pendulum", total_steps=args.total_steps, changes=changes)
    except ConfigError as err:
        parser.error(str(err))
    for obs_on, rew_on in itertools.product((True, False), repeat=2):
        config = base.replace(normalize_obs=obs_on, normalize_reward=rew_on)
        out = os.path.join(args.out, f"obs{int(obs_on)}_rew{int(rew_on)}")
        t0 = time.time()
        result = experiment.run(
            config,
            "td3,std3_c_lin",
            args.seeds,
            out,
            overwrite=True,
            progress=False,
            make_plots=False,
        )
        td3, c_lin = result["variants"]["td3"], result["variants"]["std3_c_lin"]
        per_seed = {
            v: {
                s: round(x["best_return_mean"], 1)
                for s, x in result["variants"][v]["per_seed"].items()
            }
            for v in ("td3", "std3_c_lin")
        }
        print(
            json.dumps(
                {
                    "normalize_obs": obs_on,
                    "normalize_reward": rew_on,
                    "td3_median_seed_return": round(td3["median_seed_return"], 1),
                    "td3_return": round(td3["return_mean"], 1),
                    "c_lin_return": round(c_lin["return_mean"], 1),
                    "c_lin_return_change_pct": round(c_lin["return_change_pct"], 1),
                    "c_lin_roughness_ratio": round(
                        c_lin["roughness_mean"] / td3["roughness_mean"], 3
                    ),
                    "td3_roughness": td3["roughness_mean"],
                    "per_seed_best_returns": per_seed,
                    "total_steps": config.total_steps,
                    "seeds": args.seeds,
                    "wall_s": round(time.time() - t0, 1),
                    "machine": machine_info(),
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
