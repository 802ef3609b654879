"""Shared pieces of the reliability tests: the tiny CLI training configs, subprocess
helpers, run-directory checks and the kill-and-resume trial (see docs/RELIABILITY.md)."""

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time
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


@dataclasses.dataclass(frozen=True)
class Setup:
  """A kill-and-resume subject: a CLI training command of a tiny config with a save
  after every chunk (one metrics.jsonl line each) and the replay saved.

  `args` are the command's arguments but --out (`{low}` stands for a trained
  low-level policy's run directory, `argv(low=...)`).
  """
  name: str
  command: str  # 'train' or 'train-meta'
  args: tuple[str, ...]
  steps: int
  chunk: int  # env steps (meta-steps) per chunk

  def argv(self, out, *extra, low=None) -> list[str]:
    args = [a.format(low=low) for a in self.args]
    return [self.command, *args, '--out', str(out), *extra]


PROBE = Setup(ENV, 'train', tuple(ARGS), STEPS, CHUNK)

# The real envs (docs/RELIABILITY.md): the Turtlebot with its camera (12x16 RGB), the
# hexapod (proprioception) through a meta-env over its gaits (its actions are
# continuous), and a meta-env over trained Turtlebot policies, with each learner. 4
# envs, 10 chunks, a save after each, an evaluation at the end (the probe trials cover
# evaluations in between: here each would trace the MJX env again, ~10-30 s a process).
_NET = ('conv_features=4', 'conv_kernels=3', 'conv_strides=2', 'mlp_features=8', 'hidden=8')
_COMMON = ('save_replay=true', 'episode_length=20', 'eval_episodes=4', 'keep_checkpoints=2',
           'epsilon_decay_steps=100') + _NET
_LEARNERS = {
    # 20 env steps per chunk: 4 envs x 5 iterations.
    'dqn': (200, 20, ('iterations_per_chunk=5', 'replay_size=200', 'batch_size=8',
                      'burn_in=20', 'updates_per_iteration=1', 'target_update_period=10')),
    # 24 per chunk: 4 envs x 3 rollouts of 2 steps.
    'pqn': (240, 24, ('iterations_per_chunk=3', 'rollout_steps=2', 'minibatches=2',
                      'epochs=1')),
}
_CAMERA = ('--env-set', 'width=16', '--env-set', 'height=12')
_ENVS = {
    'turtlebot': ('train', ('--env', 'turtlebot-tiny', *_CAMERA)),
    'hexapod-meta': ('train-meta', ('--env', 'hexapod-flat', '--env-set', 'obs=proprio',
                                    '--low', 'fast', 'high', '--n-steps', '2')),
    'turtlebot-meta': ('train-meta', ('--env', 'turtlebot-tiny', *_CAMERA, '--low', '{low}',
                                      '{low}', '--n-steps', '2')),
}


def real_setup(env: str, learner: str) -> Setup:
  """The tiny config of `env` (a key of `_ENVS`) with `learner` ('dqn' or 'pqn')."""
  command, env_args = _ENVS[env]
  steps, chunk, sets = _LEARNERS[learner]
  sets = _COMMON + sets + (f'checkpoint_every={chunk}', f'eval_every={steps}')
  args = (*env_args, '--learner', learner, '--steps', str(steps), '--num-envs', '4',
          '--seed', '0', '--no-progress', *[a for s in sets for a in ('--set', s)])
  return Setup(f'{env}-{learner}', command, args, steps, chunk)


REAL_SETUPS = [real_setup(e, l) for e in _ENVS for l in _LEARNERS]


def start_train(out, log_path, extra=(), setup: Setup = PROBE, low=None) -> subprocess.Popen:
  """Starts the training command of `setup` into `out` (stdout+stderr to `log_path`)."""
  log = open(log_path, 'w')
  return subprocess.Popen([sys.executable, '-m', 'mjxnav.cli',
                           *map(str, setup.argv(out, *extra, low=low))],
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


# ---------------------------------------------------------------- kill-and-resume trials

SIGNALS = (signal.SIGKILL, signal.SIGTERM, signal.SIGINT)
RESUMED = re.compile(r'resuming from .*/checkpoints/last/(\d+) at ([\d,]+) env steps')


def wait_for_save(proc, out, nth, deadline) -> bool:
  """Polls until the `nth` distinct unfinished orbax save appears (True), or the
  process exits or time runs out (False)."""
  seen = set()
  while time.perf_counter() < deadline and proc.poll() is None:
    for name in tmp_dirs(out):
      seen.add(name)
      if len(seen) >= nth:
        return True
    time.sleep(0.0005)
  return False


def check_after_kill(out, setup: Setup, tally):
  """The run directory invariants that must hold whenever a process dies; returns the
  newest finished `last` step (None: none)."""
  recs, cut = metrics(out)
  tally['cut_metrics_lines'] += cut
  steps = [r['env_steps'] for r in recs]
  assert steps == [setup.chunk * (i + 1) for i in range(len(steps))], steps
  last = finished_steps(out / 'checkpoints' / 'last')
  if last:
    assert last[-1] <= (steps[-1] if steps else 0), (last, steps)  # the log covers it
  tally['checkpoints_restored'] += restore_all(out)
  return last[-1] if last else None


def check_resume_line(log, before):
  """A resume names the newest finished checkpoint it found (if it got that far)."""
  text = open(log).read()
  m = RESUMED.search(text)
  if before:
    if m:
      assert int(m.group(1)) == before[-1] == int(m.group(2).replace(',', '')), text
  elif 'starting a new run' not in text:
    assert not m, text


def kill_once(out, log, rng, sig, mode, tally, extra=(), *, setup: Setup = PROBE, low=None,
              start_budget_s: float, run_budget_s: float, from_start: float = 0.5):
  """Starts (or resumes) a run of `setup`, kills it with `sig` at a random time or
  inside its nth save, checks the directory; returns (newest finished checkpoint,
  finished).

  'time' kills land uniformly within `start_budget_s` of the process start (a share
  `from_start` of them: imports, compiles) or within `run_budget_s` of its first
  logged chunk; 'save' kills right after the nth unfinished save appears.
  """
  before = finished_steps(out / 'checkpoints' / 'last')
  log_file = out / 'metrics.jsonl'
  stamp = log_file.stat().st_mtime_ns if log_file.exists() else None
  proc = start_train(out, log, ['--resume', *extra], setup, low)
  start = time.perf_counter()
  if mode == 'save':
    nth = int(rng.integers(1, min(setup.steps // setup.chunk, 16)))
    hit = wait_for_save(proc, out, nth, start + 600)
  else:
    budget = start_budget_s
    if rng.random() >= from_start:  # from when training starts: metrics.jsonl written
      while (proc.poll() is None and time.perf_counter() < start + 600 and
             (log_file.stat().st_mtime_ns if log_file.exists() else None) == stamp):
        time.sleep(0.005)
      start, budget = time.perf_counter(), run_budget_s
    deadline = start + float(rng.uniform(0.05, budget))
    while proc.poll() is None and time.perf_counter() < deadline:
      time.sleep(0.005)
    hit = False
  if proc.poll() is not None:  # finished before the kill landed
    assert proc.returncode == 0, open(log).read()
    tally['finished_before_kill'] += 1
    check_resume_line(log, before)
    return check_after_kill(out, setup, tally), True
  in_save = bool(tmp_dirs(out))
  proc.send_signal(sig)
  rcode = proc.wait(timeout=300)
  text = open(log).read()
  assert 'Traceback' not in text or sig == signal.SIGINT, text  # SIGINT in an import
  tally[f'kills_{signal.Signals(sig).name}'] += 1
  tally['kills_inside_a_save'] += bool(hit or in_save)
  if sig == signal.SIGKILL:
    tally['saves_cut_by_SIGKILL'] += bool(tmp_dirs(out))
  newest = check_after_kill(out, setup, tally)
  if (sig != signal.SIGKILL and rcode == 0 and newest == setup.steps
      and 'interrupted; resume with --resume' not in text):
    # The signal landed after the last chunk (the process was exiting): a finished run.
    tally['finished_before_kill'] += 1
    check_resume_line(log, before)
    return newest, True
  if sig != signal.SIGKILL and rcode == 0:
    # Caught: the chunk finished, was logged and saved, and the run said so.
    tally['graceful_stops'] += 1
    assert 'interrupted; resume with --resume' in text, text
    assert newest == metrics(out)[0][-1]['env_steps']
  check_resume_line(log, before)
  return newest, False


def finish(out, setup: Setup, tally, extra=(), low=None):
  """`--resume`s the run of `setup` in `out` to its end; checks that it named the
  newest finished checkpoint and completed."""
  before = finished_steps(out / 'checkpoints' / 'last')
  res = cli(setup.argv(out, '--resume', *extra, low=low), timeout=600)
  assert res.returncode == 0, res.stdout + res.stderr
  assert 'Traceback' not in res.stderr, res.stderr
  tally['resumes'] += 1
  m = RESUMED.search(res.stdout)
  if before:
    assert m and int(m.group(1)) == before[-1], res.stdout
  else:
    assert 'starting a new run' in res.stdout, res.stdout
  assert f'trained {setup.steps:,} env steps' in res.stdout, res.stdout
  recs, cut = metrics(out)
  assert not cut and [r['env_steps'] for r in recs] == list(
      range(setup.chunk, setup.steps + 1, setup.chunk))
  restore_all(out)


def assert_bit_identical(out, ref):
  """The finished run `out` equals the uninterrupted `ref`: every metrics line but
  wall-clock fields, the best checkpoint's record and every array of the last
  checkpoint (params, target, optimizer, replay, env states, key, counters)."""
  from mjxnav import dqn
  assert [strip(r) for r in metrics(out)[0]] == [strip(r) for r in metrics(ref)[0]]
  assert dqn.load_policy(out)[1]['best'] == dqn.load_policy(ref)[1]['best']
  step = finished_steps(Path(ref) / 'checkpoints' / 'last')[-1]
  assert finished_steps(Path(out) / 'checkpoints' / 'last')[-1] == step
  a, b = (_saved_arrays(Path(d) / 'checkpoints' / 'last' / str(step)) for d in (out, ref))
  assert a.keys() == b.keys() and len(a) > 10
  for k in a:
    np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def _saved_arrays(step_dir) -> dict:
  import orbax.checkpoint as ocp
  ckpt = ocp.StandardCheckpointer()
  out = {}
  for item in ('params', 'state'):
    _flatten(ckpt.restore(step_dir.absolute() / item), item, out)
  return out


def _flatten(tree, prefix, out):
  if isinstance(tree, dict):
    for k, v in tree.items():
      _flatten(v, f'{prefix}/{k}', out)
  elif isinstance(tree, (list, tuple)):
    for i, v in enumerate(tree):
      _flatten(v, f'{prefix}/{i}', out)
  else:
    out[prefix] = np.asarray(tree)
