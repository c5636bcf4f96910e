"""Can one run use both CPU cores by splitting its twin critics over two XLA devices?

Times one TD3 run's update block (a `lax.scan` of `--blocks` of them, best of 5 calls) in
three placements on a host forced to 2 devices: all on one device; the whole state
replicated on both; and the twin-critic axis (critic parameters, their targets and Adam
moments, leading axis 2) split over the two with a `NamedSharding`, everything else
replicated, the rest left to GSPMD.

    python -m benchmarks.twin_split [--batch-size 100] [--blocks 200]
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from benchmarks import _common
from std3_jax import trainer
from std3_jax.provenance import machine_info
from std3_jax.variants import make_hyperparams

PLACEMENTS = ("one device", "replicated on 2", "twins split over 2")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-size", type=int, default=100)
    parser.add_argument("--blocks", type=int, default=200)
    args = parser.parse_args()
    _common.setup_process(host_devices=2, compilation_cache=False)
    config = _common.peers_setup(batch_size=args.batch_size, total_steps=2000)
    setup = trainer.make_setup(config)
    init = jax.jit(lambda k: trainer.init(setup, k, make_hyperparams(config, "td3")))
    state = jax.block_until_ready(init(jax.random.PRNGKey(0)))
    mesh = Mesh(jax.devices()[:2], ("twin",))
    replicated, split = NamedSharding(mesh, P()), NamedSharding(mesh, P("twin"))

    def place(placement: str):
        copy = jax.tree.map(jnp.copy, state)
        if placement == "one device":
            return jax.device_put(copy, jax.devices()[0])

        def put(path, x):
            twin = (
                placement == "twins split over 2"
                and "critic" in jax.tree_util.keystr(path)
                and getattr(x, "ndim", 0) >= 1
                and x.shape[0] == 2
            )
            return jax.device_put(x, split if twin else replicated)

        return jax.tree_util.tree_map_with_path(put, copy)

    def blocks(s):
        step = lambda s, _: (trainer.update_block(setup, s, collect=False)[0], None)  # noqa: E731
        return jax.lax.scan(step, s, None, length=args.blocks)[0]

    rows = []
    for placement in PLACEMENTS:
        timing = _common.time_jitted(
            jax.jit(blocks, donate_argnums=0),
            (place(placement),),
            repeats=5,
            next_args=lambda output, _: (output,),  # the donated state, threaded through
        )
        best = timing.best_s
        rows.append({"placement": placement, "update_block_ms": round(best / args.blocks * 1e3, 3)})
        print(rows[-1], flush=True)
    report = {"benchmark": "twin_split", "batch_size": args.batch_size, "machine": machine_info()}
    print(json.dumps(report | {"rows": rows}, indent=2))


if __name__ == "__main__":
    main()
