"""Shared pieces of the reliability tests: the tiny CLI training config, subprocess
helpers and run-directory checks (see docs/RELIABILITY.md)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
ENV = 'probe-obs-action'
STEPS, CHUNK = 3200, 160  # 20 chunks of 16 envs x 10 iterations
SETS = ['iterations_per_chunk=10', 'replay_size=800', 'burn_in=64', 'batch_size=16',
        'updates_per_iteration=1', 'mlp_features=8', 'hidden=8', 'episode_length=5',
        'eval_every=640', 'eval_episodes=16', 'checkpoint_every=160', 'keep_checkpoints=2',
        'target_update_period=50', 'learning_rate=1e-3', 'epsilon_decay_steps=1600',
        'save_replay=true']
# The CLI arguments of the tiny run (a save after every chunk, an eval every 4).
ARGS = ['--env', ENV, '--steps', str(STEPS), '--num-envs', '16', '--seed', '0',
        '--no-progress'] + [a for s in SETS for a in ('--set', s)]
OVERRIDES = [f'total_steps={STEPS}', 'num_envs=16', 'seed=0'] + SETS


def config(*extra: str):
  """The DQNConfig the CLI builds from ARGS (and `extra` key=value overrides)."""
  from mjxnav import config as config_lib, dqn
  return config_lib.apply_overrides(dqn.DQNConfig(), OVERRIDES + list(extra))


def resumed(out, **changes):
  """The saved config of run `out`, with `changes` (resumable fields)."""
  import dataclasses
  from mjxnav.dqn import runner
  return dataclasses.replace(runner.saved_config(out), **changes)
WALL_CLOCK = ('time', 'steps_per_s')


def cli_env(**extra) -> dict:
  """Environment of a `python -m mjxnav.cli` subprocess: CPU, this checkout, the
  test suite's persistent compilation cache (so each process compiles little)."""
  env = dict(os.environ)
  env.update(PYTHONPATH=str(ROOT), JAX_PLATFORMS='cpu',
             JAX_COMPILATION_CACHE_DIR=str(ROOT / '.jax_cache'),
             JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS='0',
             JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES='0', PYTHONUNBUFFERED='1')
  env.update(extra)
  return env


def cli(args, timeout=300, **env_extra) -> subprocess.CompletedProcess:
  """Runs `python -m mjxnav.cli ARGS` to completion."""
  return subprocess.run([sys.executable, '-m', 'mjxnav.cli', *map(str, args)],
                        env=cli_env(**env_extra), capture_output=True, text=True,
                        timeout=timeout, cwd=ROOT)


def start_train(out, log_path, extra=()) -> subprocess.Popen:
  """Starts `mjxnav train` of the tiny config into `out` (stdout+stderr to `log_path`)."""
  log = open(log_path, 'w')
  return subprocess.Popen([sys.executable, '-m', 'mjxnav.cli', 'train', *ARGS,
                           '--out', str(out), *extra],
                          env=cli_env(), stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)


def metrics(out) -> tuple[list[dict], bool]:
  """metrics.jsonl's records and whether its last line was cut (no newline).

  Raises AssertionError if any complete line does not parse.
  """
  path = Path(out) / 'metrics.jsonl'
  if not path.exists():
    return [], False
  text = path.read_text()
  lines = text.split('\n')
  tail = lines.pop()  # '' when the file ends with a newline
  return [json.loads(line) for line in lines], bool(tail)


def strip(rec: dict) -> dict:
  return {k: v for k, v in rec.items() if k not in WALL_CLOCK}


def finished_steps(mngr_dir) -> list[int]:
  d = Path(mngr_dir)
  return sorted(int(p.name) for p in d.iterdir() if p.name.isdigit()) if d.is_dir() else []


def tmp_dirs(out) -> list[str]:
  """orbax's unfinished-save directories under OUT/checkpoints/{last,best}."""
  found = []
  for sub in ('last', 'best'):
    d = Path(out) / 'checkpoints' / sub
    try:
      found += [f'{sub}/{n}' for n in os.listdir(d) if 'tmp' in n]
    except FileNotFoundError:
      pass
  return found


def restore_all(out) -> int:
  """Restores every finished checkpoint of OUT (meta, params, and state in `last`)
  with orbax, without templates; returns how many. Raises on any unreadable one."""
  import orbax.checkpoint as ocp
  n = 0
  ckpt = ocp.StandardCheckpointer()
  for sub, items in (('last', ('params', 'state')), ('best', ('params',))):
    for step in finished_steps(Path(out) / 'checkpoints' / sub):
      d = (Path(out) / 'checkpoints' / sub / str(step)).absolute()
      meta = json.loads((d / 'meta' / 'metadata').read_text())
      assert meta['env_steps'] == step, (d, meta['env_steps'])
      for item in items:
        tree = ckpt.restore(d / item)
        leaves = [np.asarray(x) for x in _leaves(tree)]
        assert leaves and all(np.isfinite(x).all() for x in leaves
                              if np.issubdtype(x.dtype, np.floating)), d / item
      n += 1
  return n


def _leaves(tree):
  if isinstance(tree, dict):
    for v in tree.values():
      yield from _leaves(v)
  elif isinstance(tree, (list, tuple)):
    for v in tree:
      yield from _leaves(v)
  else:
    yield tree
