#!/usr/bin/env bash
# GPU session 1 (device tool; wheels carried in .whl/): checks, benchmarks, and the
# Turtlebot low-level policies. Writes everything under $OUT.
#   stage: check | bench | low | meta | all
set -u
# (On a warm machine pip warns about every package already in /tmp/site: dropped.)
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl \
  2> >(grep -v 'already exists' >&2) || exit 1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
# A wheel missing from .whl/ would otherwise fail every stage one by one, minutes in.
python3 -c "import mujoco, mujoco.mjx, brax, flashbax" || {
  echo "missing wheels: run bash ../shared/gpu/fetch-wheels.sh && bash ../shared/gpu/fetch-wheels.sh flashbax here (then drop the wheels docs/DEVELOPING.md names)"; exit 1; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $OUT/gpu.txt
python3 -c "import jax; print(jax.__version__, jax.devices())" | tee -a $OUT/gpu.txt
stage=${1:-all}
run() { echo "== $*"; "$@"; }
if [[ $stage == check || $stage == all ]]; then
  # The renderer's mj_ray / segmentation oracles on the GPU (TF32 would show here).
  JAX_PLATFORMS=cuda timeout 150 python3 -m pytest -x -q -p no:cacheprovider \
    tests/test_renderer.py -k "mj_ray or lidar or columns" 2>&1 | tail -5 | tee $OUT/check.txt
fi
if [[ $stage == bench || $stage == all ]]; then
  run timeout 240 python3 -m mjxnav.cli bench --env turtlebot-compound --num-envs 1024 4096 16384 \
    --sections physics render --json $OUT/bench_render.json 2>&1 | tail -20
  run timeout 200 python3 -m mjxnav.cli bench --env turtlebot-compound --num-envs 2048 \
    --sections meta train --set batch_size=512 --set updates_per_iteration=4 \
    --json $OUT/bench_train.json 2>&1 | tail -8
fi
