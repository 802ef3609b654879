"""Interruption on the real envs: the kill-and-resume trials of
test_reliability_interrupt on the Turtlebot with its camera (12x16 RGB), the hexapod
through a meta-env over its gaits (`train-meta --low fast high`: its actions are
continuous; proprioception) and a meta-env over trained Turtlebot policies, each with the DQN and the
PQN learner (`reliability_common.REAL_SETUPS`), the replay saved.

Every MJX state holds zero-size arrays (a model without mocap bodies has an empty
`mocap_pos`...), which orbax refuses: the checkpoints save them as stand-ins. A trial
kills a real `mjxnav train`/`train-meta` process with SIGINT, SIGTERM or SIGKILL, at a
random time after its first chunk or inside its nth save (in the soak 30% are killed
again on resume), checks the run directory after each kill, resumes it to the end and
requires the finished run to be bit-identical to an uninterrupted one (every metrics
line but wall-clock fields, the best checkpoint's record, every array of the last
checkpoint: params, optimizer, replay, env states, key).

CI runs MJXNAV_ENV_TRIALS (default 2: the Turtlebot with its camera and DQN, the
hexapod's meta-env with PQN) trials; the soak of docs/RELIABILITY.md runs 54 (9
per env and learner). MJXNAV_TRIALS_REPORT=PATH writes the tallies as JSON after
every trial.
"""

import collections
import json
import os
import shutil
import time

import numpy as np
import pytest

import reliability_common as rc
from mjxnav import cli

# The order trials take the setups in: CI's first, then the other learner of each env.
ORDER = ['turtlebot-dqn', 'hexapod-meta-pqn', 'turtlebot-meta-dqn', 'turtlebot-pqn',
         'hexapod-meta-dqn', 'turtlebot-meta-pqn']
SETUPS = {s.name: s for s in rc.REAL_SETUPS}
TRIALS = int(os.environ.get('MJXNAV_ENV_TRIALS', '2'))


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
  """`reference(name)`: (run directory, seconds its chunks took, low-level policy) of
  the uninterrupted run of a setup, run once in this process (`cli.main`, as the
  trials' processes run it)."""
  runs = {}

  def get(name):
    if name not in runs:
      setup = SETUPS[name]
      low = get('turtlebot-dqn')[0] if '{low}' in setup.args else None
      out = tmp_path_factory.mktemp(name)
      assert cli.main(setup.argv(out, low=low)) == 0
      times = [r['time'] for r in rc.metrics(out)[0]]
      runs[name] = (out, times[-1] - times[0], low)
    return runs[name]
  return get


def test_the_setups_are_the_real_envs_with_both_learners():
  assert sorted(ORDER) == sorted(SETUPS)
  commands = {(s.command, s.args[s.args.index('--env') + 1],
               s.args[s.args.index('--learner') + 1]) for s in rc.REAL_SETUPS}
  assert commands == {(c, e, l) for c, e in (('train', 'turtlebot-tiny'),
                                            ('train-meta', 'hexapod-flat'),
                                            ('train-meta', 'turtlebot-tiny'))
                      for l in ('dqn', 'pqn')}
  for s in rc.REAL_SETUPS:
    assert 'save_replay=true' in s.args and f'checkpoint_every={s.chunk}' in s.args


def _report(tally):
  path = os.environ.get('MJXNAV_TRIALS_REPORT')
  if path:
    tmp = f'{path}.tmp'
    with open(tmp, 'w') as f:
      json.dump(dict(tally), f, indent=1, sort_keys=True)
    os.replace(tmp, path)


@pytest.mark.slow
def test_kill_and_resume_trials_on_the_real_envs(reference, tmp_path, capsys):
  rng = np.random.default_rng(20260101)
  tally = collections.Counter()
  t0 = time.perf_counter()
  for trial in range(TRIALS):
    setup = SETUPS[ORDER[trial % len(ORDER)]]
    ref_out, span, low = reference(setup.name)
    out = tmp_path / f'trial{trial}'
    log = tmp_path / f'trial{trial}.log'
    if trial < 6:  # every (signal, mode) pair early, then at random
      sig, mode = rc.SIGNALS[trial % 3], ('save', 'time')[(trial // 3) % 2]
    else:
      sig, mode = rc.SIGNALS[int(rng.integers(3))], ('save', 'time')[int(rng.integers(2))]
    # CI's trials kill once (each process costs ~0.5-2 minutes of imports and tracing
    # on 2 cores); in the soak 30% of the trials kill the resumed process again.
    kills = 2 if rng.random() < 0.3 and trial >= 3 else 1
    finished = False
    for _ in range(kills):
      _, finished = rc.kill_once(out, log, rng, sig, mode, tally, setup=setup, low=low,
                                 start_budget_s=0.0, run_budget_s=span, from_start=0.0)
      if finished:
        break
      sig = rc.SIGNALS[int(rng.integers(3))]
    if not finished:
      rc.finish(out, setup, tally, low=low)
    rc.assert_bit_identical(out, ref_out)
    tally['bit_identical_to_uninterrupted'] += 1
    tally[f'trials_{setup.name}'] += 1
    tally['trials'] += 1
    shutil.rmtree(out)
    tally['minutes'] = round((time.perf_counter() - t0) / 60, 1)
    _report(tally)  # after every trial: a soak stopped early keeps its counts
  with capsys.disabled():
    print(dict(tally))
  assert tally['trials'] == TRIALS
