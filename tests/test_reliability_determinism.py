"""Determinism on CPU: the same seed and config give bit-identical training (params,
target, optimizer, replay, env states, key, metrics but wall-clock fields) in two
runs (a CLI subprocess and an in-process run), resuming without the replay is
deterministic too, and evaluation is reproducible from its seed, across processes.
(Resume with the replay equals an uninterrupted run: test_runner and the kill
trials of test_reliability_interrupt.)"""

import json
import shutil

import jax
import numpy as np
import orbax.checkpoint as ocp

import reliability_common as rc
from mjxnav import cli, dqn
from mjxnav.dqn import trainer


def _by_path(tree):
  """{(names of the path): leaf}, the same for a live pytree and orbax's untemplated
  restore of it (which turns dataclasses and tuples into dicts and lists)."""
  def name(k):
    for attr in ('key', 'name', 'idx'):
      if hasattr(k, attr):
        return str(getattr(k, attr))
    return str(k)
  flat, _ = jax.tree_util.tree_flatten_with_path(tree)
  return {tuple(name(k) for k in path): np.asarray(x) for path, x in flat}


def _assert_same_by_path(saved, live):
  a, b = _by_path(saved), _by_path(live)
  assert a.keys() == b.keys() and a
  for k in a:
    np.testing.assert_array_equal(a[k], b[k], err_msg=str(k))


def _assert_trees_equal(a, b):
  la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
  assert len(la) == len(lb) and la
  for x, y in zip(la, lb):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_same_seed_and_config_train_bit_identically(reference_run, tmp_path):
  ref, _, _ = reference_run
  res = dqn.train(rc.ENV, rc.config(), tmp_path, progress=False)
  assert [rc.strip(r) for r in rc.metrics(tmp_path)[0]] == \
      [rc.strip(r) for r in rc.metrics(ref)[0]]
  saved = ocp.StandardCheckpointer().restore(
      (ref / 'checkpoints' / 'last' / str(rc.STEPS) / 'state').absolute())
  assert set(saved) == set(trainer.STATE_FIELDS + trainer.REPLAY_FIELDS)
  for field, tree in saved.items():
    _assert_same_by_path(tree, getattr(res.state, field))
  assert res.best == dqn.load_policy(ref)[1]['best']


def test_resume_without_replay_is_deterministic(tmp_path):
  dqn.train(rc.ENV, rc.config('save_replay=false', 'total_steps=1600'), tmp_path / 'a',
            progress=False)
  shutil.copytree(tmp_path / 'a', tmp_path / 'b')
  a, b = (dqn.train(rc.ENV, rc.resumed(tmp_path / d, total_steps=rc.STEPS), tmp_path / d,
                    resume=True, progress=False) for d in 'ab')
  assert a.restored_step == b.restored_step == 1600
  _assert_trees_equal(a.state, b.state)
  assert [rc.strip(r) for r in rc.metrics(tmp_path / 'a')[0]] == \
      [rc.strip(r) for r in rc.metrics(tmp_path / 'b')[0]]


def test_eval_is_reproducible_from_its_seed(reference_run, capsys):
  ref, _, _ = reference_run
  argv = ['eval', '--env', rc.ENV, '--policy', str(ref), '--episodes', '64', '--json']
  results = []
  for seed in (5, 5, 6):
    assert cli.main(argv + ['--seed', str(seed)]) == 0
    results.append(json.loads(capsys.readouterr().out))
  assert results[0] == results[1]
  assert 0.0 <= results[2]['success_rate'] <= 1.0
  proc = rc.cli(argv + ['--seed', '5'])  # another process, same numbers
  assert proc.returncode == 0, proc.stderr
  assert json.loads(proc.stdout) == results[0]
