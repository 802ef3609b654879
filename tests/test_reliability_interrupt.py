"""Interruption: real `mjxnav train` processes killed by SIGINT, SIGTERM and SIGKILL at
random moments (some inside a checkpoint save), then `--resume`d until they finish.

After every kill: every complete metrics line parses and they run chunk by chunk with
no gap or duplicate, the log covers the newest checkpoint, and every finished
checkpoint restores. Every `--resume` says which checkpoint it restored (the newest
finished one), continues and completes; with the replay saved the finished run is
bit-identical (metrics, best checkpoint, every array of the last checkpoint) to one
never interrupted. The same trials on the real envs: test_reliability_interrupt_envs.

CI runs MJXNAV_TRIALS (default 5) trials; `MJXNAV_TRIALS=50` is the soak of
docs/RELIABILITY.md. MJXNAV_TRIALS_REPORT=PATH writes the tallies as JSON.
"""

import collections
import json
import os
import shutil

import numpy as np
import pytest

from mjxnav import dqn
import reliability_common as rc

TRIALS = int(os.environ.get('MJXNAV_TRIALS', '5'))


@pytest.mark.slow
def test_kill_and_resume_trials(reference_run, tmp_path):
  ref_out, ref_seconds, _ = reference_run
  rng = np.random.default_rng(20240601)
  tally = collections.Counter()
  for trial in range(TRIALS):
    out = tmp_path / f'trial{trial}'
    log = tmp_path / f'trial{trial}.log'
    replay = trial % 4 != 3  # one in four without the replay: continues, not identical
    extra = [] if replay else ['--set', 'save_replay=false']
    # Cover every (signal, mode) pair early, then draw at random.
    if trial < 6:
      sig, mode = rc.SIGNALS[trial % 3], ('save', 'time')[(trial // 3) % 2]
    else:
      sig, mode = rc.SIGNALS[int(rng.integers(3))], ('save', 'time')[int(rng.integers(2))]
    kills = 2 if rng.random() < 0.3 else 1
    finished = False
    for _ in range(kills):
      _, finished = rc.kill_once(out, log, rng, sig, mode, tally, extra,
                                 start_budget_s=ref_seconds, run_budget_s=ref_seconds / 2)
      if finished:
        break
      sig = rc.SIGNALS[int(rng.integers(3))]
    if not finished:
      rc.finish(out, rc.PROBE, tally, extra)
    _, meta = dqn.load_policy(out, which='last')
    assert meta['env_steps'] == rc.STEPS
    if replay:
      rc.assert_bit_identical(out, ref_out)
      tally['bit_identical_to_uninterrupted'] += 1
    tally['trials'] += 1
    shutil.rmtree(out)
  report = os.environ.get('MJXNAV_TRIALS_REPORT')
  if report:
    with open(report, 'w') as f:
      json.dump(dict(tally), f, indent=1, sort_keys=True)
  print(dict(tally))
  assert tally['trials'] == TRIALS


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
