"""Interruption: real `mjxnav train` processes killed by SIGINT, SIGTERM and SIGKILL at
random moments (some inside a checkpoint save), then `--resume`d until they finish.

After every kill: every complete metrics line parses and they run chunk by chunk with
no gap or duplicate, the log covers the newest checkpoint, and every finished
checkpoint restores. Every `--resume` says which checkpoint it restored (the newest
finished one), continues and completes; with the replay saved the finished run is
bit-identical (params, metrics, best checkpoint) to one never interrupted.

CI runs MJXNAV_TRIALS (default 5) trials; `MJXNAV_TRIALS=50` is the soak of
docs/RELIABILITY.md. MJXNAV_TRIALS_REPORT=PATH writes the tallies as JSON.
"""

import collections
import json
import os
import re
import shutil
import signal
import time

import numpy as np
import pytest

from mjxnav import dqn
import reliability_common as rc

TRIALS = int(os.environ.get('MJXNAV_TRIALS', '5'))
SIGNALS = (signal.SIGKILL, signal.SIGTERM, signal.SIGINT)
RESUMED = re.compile(r'resuming from .*/checkpoints/last/(\d+) at ([\d,]+) env steps')


def _wait_for_save(proc, out, nth, deadline):
  """Polls until the `nth` distinct unfinished orbax save appears (True), or the
  process exits or time runs out (False)."""
  seen = set()
  while time.perf_counter() < deadline and proc.poll() is None:
    for name in rc.tmp_dirs(out):
      seen.add(name)
      if len(seen) >= nth:
        return True
    time.sleep(0.0005)
  return False


def _check_after_kill(out, tally):
  """The run directory invariants that must hold whenever a process dies."""
  recs, cut = rc.metrics(out)
  tally['cut_metrics_lines'] += cut
  steps = [r['env_steps'] for r in recs]
  assert steps == [rc.CHUNK * (i + 1) for i in range(len(steps))], steps
  last = rc.finished_steps(out / 'checkpoints' / 'last')
  if last:
    assert last[-1] <= (steps[-1] if steps else 0), (last, steps)  # the log covers it
  tally['checkpoints_restored'] += rc.restore_all(out)
  return last[-1] if last else None


def _kill_once(out, log, rng, sig, mode, budget_s, tally, extra):
  """Starts (or resumes) a run, kills it with `sig` at a random time or inside its
  nth save, checks the directory; returns (newest finished checkpoint, finished)."""
  before = rc.finished_steps(out / 'checkpoints' / 'last')
  proc = rc.start_train(out, log, ['--resume', *extra])
  start = time.perf_counter()
  if mode == 'save':
    hit = _wait_for_save(proc, out, int(rng.integers(1, 16)), start + budget_s)
  else:  # a random time from the start (imports, compiles) or from the first chunk
    if rng.random() < 0.5:
      while (proc.poll() is None and not (out / 'metrics.jsonl').exists()
             and time.perf_counter() < start + budget_s):
        time.sleep(0.005)
      start = time.perf_counter()
      budget_s /= 2
    deadline = start + float(rng.uniform(0.05, budget_s))
    while proc.poll() is None and time.perf_counter() < deadline:
      time.sleep(0.005)
    hit = False
  if proc.poll() is not None:  # finished before the kill landed
    assert proc.returncode == 0, open(log).read()
    tally['finished_before_kill'] += 1
    _check_resume_line(log, before)
    return _check_after_kill(out, tally), True
  in_save = bool(rc.tmp_dirs(out))
  proc.send_signal(sig)
  rcode = proc.wait(timeout=120)
  text = open(log).read()
  assert 'Traceback' not in text or sig == signal.SIGINT, text  # SIGINT in an import
  tally[f'kills_{signal.Signals(sig).name}'] += 1
  tally['kills_inside_a_save'] += bool(hit or in_save)
  if sig == signal.SIGKILL:
    tally['saves_cut_by_SIGKILL'] += bool(rc.tmp_dirs(out))
  newest = _check_after_kill(out, tally)
  if (sig != signal.SIGKILL and rcode == 0 and newest == rc.STEPS
      and 'interrupted; resume with --resume' not in text):
    # The signal landed after the last chunk (the process was exiting): a finished run.
    tally['finished_before_kill'] += 1
    _check_resume_line(log, before)
    return newest, True
  if sig != signal.SIGKILL and rcode == 0:
    # Caught: the chunk finished, was logged and saved, and the run said so.
    tally['graceful_stops'] += 1
    assert 'interrupted; resume with --resume' in text, text
    assert newest == rc.metrics(out)[0][-1]['env_steps']
  _check_resume_line(log, before)
  return newest, False


def _check_resume_line(log, before):
  """A resume names the newest finished checkpoint it found (if it got that far)."""
  text = open(log).read()
  m = RESUMED.search(text)
  if before:
    if m:
      assert int(m.group(1)) == before[-1] == int(m.group(2).replace(',', '')), text
  elif 'starting a new run' not in text:
    assert not m, text


@pytest.mark.slow
def test_kill_and_resume_trials(reference_run, tmp_path):
  ref_out, ref_seconds, _ = reference_run
  ref_recs = [rc.strip(r) for r in rc.metrics(ref_out)[0]]
  ref_params, ref_meta = dqn.load_policy(ref_out, which='last')
  ref_best = dqn.load_policy(ref_out)[1]
  rng = np.random.default_rng(20240601)
  tally = collections.Counter()
  for trial in range(TRIALS):
    out = tmp_path / f'trial{trial}'
    log = tmp_path / f'trial{trial}.log'
    replay = trial % 4 != 3  # one in four without the replay: continues, not identical
    extra = [] if replay else ['--set', 'save_replay=false']
    # Cover every (signal, mode) pair early, then draw at random.
    if trial < 6:
      sig, mode = SIGNALS[trial % 3], ('save', 'time')[(trial // 3) % 2]
    else:
      sig, mode = SIGNALS[int(rng.integers(3))], ('save', 'time')[int(rng.integers(2))]
    kills = 2 if rng.random() < 0.3 else 1
    finished = False
    for _ in range(kills):
      _, finished = _kill_once(out, log, rng, sig, mode, ref_seconds, tally, extra)
      if finished:
        break
      sig = SIGNALS[int(rng.integers(3))]
    if not finished:
      before = rc.finished_steps(out / 'checkpoints' / 'last')
      res = rc.cli(['train', *rc.ARGS, '--out', out, '--resume', *extra])
      assert res.returncode == 0, res.stdout + res.stderr
      tally['resumes'] += 1
      m = RESUMED.search(res.stdout)
      if before:
        assert m and int(m.group(1)) == before[-1], res.stdout
      else:
        assert 'starting a new run' in res.stdout, res.stdout
      assert f'trained {rc.STEPS:,} env steps' in res.stdout, res.stdout
    recs, cut = rc.metrics(out)
    assert not cut and [r['env_steps'] for r in recs] == list(range(rc.CHUNK, rc.STEPS + 1, rc.CHUNK))
    rc.restore_all(out)
    params, meta = dqn.load_policy(out, which='last')
    assert meta['env_steps'] == rc.STEPS
    if replay:
      assert [rc.strip(r) for r in recs] == ref_recs, f'trial {trial}'
      for a, b in zip(_leaves(params), _leaves(ref_params)):
        np.testing.assert_array_equal(a, b)
      assert dqn.load_policy(out)[1]['best'] == ref_best['best']
      tally['bit_identical_to_uninterrupted'] += 1
    tally['trials'] += 1
    shutil.rmtree(out)
  report = os.environ.get('MJXNAV_TRIALS_REPORT')
  if report:
    with open(report, 'w') as f:
      json.dump(dict(tally), f, indent=1, sort_keys=True)
  print(dict(tally))
  assert tally['trials'] == TRIALS


def _leaves(tree):
  import jax
  return [np.asarray(x) for x in jax.tree.leaves(tree)]


def test_resume_after_a_kill_between_a_best_save_and_a_last_save(tmp_path):
  """A kill after a best save but before that chunk's `last` save leaves a best
  checkpoint newer than the restored step. The rerun reaches that step again; it
  used to save the same step again and die of orbax's StepAlreadyExistsError, on
  every resume."""
  ref = dqn.train(rc.ENV, rc.config('keep_checkpoints=100'), tmp_path / 'ref',  # every save kept
                  progress=False)
  out = tmp_path / 'run'
  shutil.copytree(tmp_path / 'ref', out)
  best_step = ref.best['env_steps']
  for step in rc.finished_steps(out / 'checkpoints' / 'last'):
    if step >= best_step:  # killed inside the `last` save of the best chunk
      shutil.rmtree(out / 'checkpoints' / 'last' / str(step))
  res = dqn.train(rc.ENV, out_dir=out, resume=True, progress=False)
  assert res.restored_step == best_step - rc.CHUNK and res.env_steps == rc.STEPS
  assert res.best == ref.best
  assert rc.finished_steps(out / 'checkpoints' / 'best') == [best_step]
  assert [rc.strip(r) for r in rc.metrics(out)[0]] == \
      [rc.strip(r) for r in rc.metrics(tmp_path / 'ref')[0]]
