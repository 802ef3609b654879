"""DQN training throughput against the number of local devices (docs/SCALING.md).

For each device count n (default 1, 2, 4, ... up to every local device) builds
`dqn.make_train(env, config, mesh=distributed.make_mesh(n))`, runs one chunk to compile
and fill the burn-in, then times `--chunks` chunks (act + env step + replay add + K
gradient updates with the all-reduce) and reports env-steps/s, updates/s, the speed-up
over the first count and the efficiency (speed-up / (n / n_first)).

Scaling modes:
  weak   (default) `--envs-per-device` envs and `--batch-per-device` samples per device:
         num_envs and batch_size grow with n (how one uses more GPUs: more envs).
  strong the global `--num-envs` and `--batch-size` fixed, split over n devices.

    python -m experiments.scaling_bench --env turtlebot-env1 --json runs/scaling.json
    python -m experiments.scaling_bench --cpu-devices 4 --env probe-pixel-corridor \\
        --envs-per-device 64 --chunks 2      # CPU: exercises the code, times nothing real

On CPU, forced host devices (`--cpu-devices`, XLA_FLAGS) share the same cores: their
numbers say nothing about GPU scaling.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time


def parse_args(argv=None):
  p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
  p.add_argument('--env', default='turtlebot-env1')
  p.add_argument('--devices', type=int, nargs='+',
                 help='device counts to time (default 1, 2, 4, ... and all local devices)')
  p.add_argument('--mode', choices=('weak', 'strong'), default='weak')
  p.add_argument('--envs-per-device', type=int, default=1024, help='weak scaling')
  p.add_argument('--batch-per-device', type=int, default=256, help='weak scaling')
  p.add_argument('--num-envs', type=int, default=4096, help='strong scaling (global)')
  p.add_argument('--batch-size', type=int, default=1024, help='strong scaling (global)')
  p.add_argument('--iterations', type=int, default=50, help='iterations per chunk')
  p.add_argument('--chunks', type=int, default=3, help='timed chunks (median reported)')
  p.add_argument('--set', metavar='KEY=VALUE', action='append', default=[],
                 help='DQNConfig overrides (e.g. updates_per_iteration=4)')
  p.add_argument('--cpu-devices', type=int,
                 help='force this many CPU host devices (sets XLA_FLAGS; CPU only)')
  p.add_argument('--json', help='write the rows as JSON here')
  return p.parse_args(argv)


def main(argv=None):
  args = parse_args(argv)
  if args.cpu_devices:
    os.environ['JAX_PLATFORMS'] = 'cpu'
    os.environ['XLA_FLAGS'] = (os.environ.get('XLA_FLAGS', '') +
                               f' --xla_force_host_platform_device_count={args.cpu_devices}')
  # Imported once XLA_FLAGS and JAX_PLATFORMS are set: jax reads them when it starts.
  import jax
  import mjxnav
  from mjxnav import config as config_lib, distributed, dqn
  from mjxnav.app import bench

  local = jax.local_device_count()
  counts = args.devices or sorted({*[2 ** i for i in range(local.bit_length())
                                     if 2 ** i <= local], local})
  if max(counts) > local:
    sys.exit(f'only {local} local devices; got --devices {counts}')
  env = mjxnav.make(args.env)
  rows = []
  base = None
  for n in counts:
    if args.mode == 'weak':
      E, B = args.envs_per_device * n, args.batch_per_device * n
    else:
      E, B = args.num_envs, args.batch_size
    # Replay: 64 steps per env (at least 64k items), burn-in of 4 iterations.
    cfg = config_lib.apply_overrides(
        dqn.DQNConfig(num_envs=E, batch_size=B, iterations_per_chunk=args.iterations,
                      burn_in=4 * E, replay_size=max(64 * E, 65_536)), args.set)
    trainer = dqn.make_train(env, cfg, mesh=distributed.make_mesh(n))
    ts = trainer.init(jax.random.PRNGKey(0))
    ts, m, compile_s, times = bench.time_training_chunks(trainer, ts, args.chunks)
    dt = statistics.median(times)
    sps = cfg.steps_per_chunk / dt
    ups = cfg.iterations_per_chunk * cfg.updates_per_iteration / dt
    if base is None:
      base = (n, sps)
    speedup = sps / base[1]
    row = {'devices': n, 'num_envs': E, 'batch_size': B,
           'envs_per_device': E // n, 'batch_per_device': B // n,
           'env_steps_per_s': sps, 'updates_per_s': ups, 'speedup': speedup,
           'efficiency': speedup / (n / base[0]), 'compile_s': compile_s,
           'chunk_s': times, 'learning_frac': float(jax.device_get(m['learning_frac'])),
           'peak_mem_mb': bench.peak_memory_mb()}
    rows.append(row)
    print(f"{n:>3} devices  E={E:<6} B={B:<5} {sps:>12,.0f} env-steps/s  "
          f"{ups:>8,.1f} updates/s  x{speedup:.2f} (efficiency {row['efficiency']:.0%})  "
          f"compile {compile_s:.0f}s", flush=True)
    del trainer, ts
  out = {'device': bench.device_description(), 'jax': jax.__version__,
         'date': time.strftime('%Y-%m-%d %H:%M:%S'), 'env': args.env, 'mode': args.mode,
         'iterations_per_chunk': args.iterations, 'overrides': args.set,
         'forced_cpu_devices': args.cpu_devices, 'rows': rows}
  if args.json:
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    with open(args.json, 'w') as f:
      json.dump(out, f, indent=1)
    print(f'wrote {args.json}')
  return out


if __name__ == '__main__':
  main()
