#!/usr/bin/env bash
# The GPU check, a few minutes on one accelerator: vmapped seeds from 1 to 256 on pendulum and
# on Brax hopper (mjx), the replay ratio, the roofline and a single run through the CLI.
#
#   bash benchmarks/gpu.sh            # writes benchmarks/results_gpu/*.json
#   OUT=/tmp/gpu bash benchmarks/gpu.sh
#
# Every script prints the machine it ran on (machine_info). Peers are not in it yet: they need
# benchmarks/peers.py, which does not exist yet.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-benchmarks/results_gpu}
PY=${PYTHON:-python}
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
echo "wrote $OUT"
