#!/usr/bin/env bash
# The GPU check on one accelerator: vmapped seeds from 1 to 256 on pendulum and on Brax hopper
# (mjx), the replay ratio, the roofline and a single run through the CLI (a few minutes), then
# the peers at 1, 16 and 256 seeds (PEERS=0 leaves them out; not yet timed on a GPU: on the
# 2-core CPU box their 1-seed rows alone take about 17 min).
#
#   bash benchmarks/gpu.sh            # writes benchmarks/results/gpu/*.json
#   OUT=/tmp/gpu PEERS=0 bash benchmarks/gpu.sh
#
# Every script prints the machine it ran on (machine_info). The peers' venv gets jax[cuda12]
# at its own jax version, so that rejax and sbx run on the GPU as ours does (JAX_EXTRA picks
# another pip extra); Stable-Baselines3 stays on CPU torch, as on the CPU box.
#
# Our jax must see the GPU: pip install -e '.[cuda12]' -c constraints.txt (or .[cuda13]).
# Where JAX finds none, the script stops before it measures or writes anything.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-benchmarks/results/gpu}
PY=${PYTHON:-python}
backend=$("$PY" -c "import jax; print(jax.default_backend())") || backend="none: jax did not import"
if [ "$backend" != gpu ]; then
    echo "gpu.sh: JAX in $PY sees no GPU (its default backend: $backend). Install the" \
        "CUDA build first: pip install -e '.[cuda12]' -c constraints.txt" >&2
    exit 2
fi
mkdir -p "$OUT"
SEEDS=1,4,16,64,256
"$PY" -m benchmarks.throughput --env pendulum --seeds "$SEEDS" --variants td3,std3_c_fix \
    --steps 1000 --repeats 2 > "$OUT/throughput_pendulum.json"
"$PY" -m benchmarks.throughput --env hopper --seeds "$SEEDS" --variants td3,std3_c_fix \
    --steps 1000 --repeats 2 > "$OUT/throughput_hopper.json"
# The replay ratio an accelerator wants: 16 envs per run, 1 critic update per env step.
"$PY" -m benchmarks.throughput --env pendulum --seeds 1,16 --variants td3 --num-envs 16 \
    --steps 1024 --repeats 2 > "$OUT/throughput_pendulum_16_envs.json"
"$PY" -m benchmarks.roofline --batch-sizes 100,256 > "$OUT/roofline.json"
"$PY" -m benchmarks.single_run --settings default,exact > "$OUT/single_run.json"
if [ "${PEERS:-1}" != 0 ]; then
    "$PY" -m benchmarks.peers --seeds 1,16,256 --peers-jax-extra "${JAX_EXTRA:-cuda12}" \
        --out "$OUT/peers.json"
fi
echo "wrote $OUT"
