"""The host loop: logs, checkpoints, exact resume, signals, policy loading."""

import dataclasses
import json
import os
import shutil
import signal

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjxnav
from mjxnav import dqn
from mjxnav.dqn import runner
from mjxnav.errors import CheckpointError, ConfigError
from mjxnav.hier import LowLevelPolicy

ENV = 'probe-obs-action'
# 16 envs x 50 iterations = 800 env steps per chunk.
OV = dict(num_envs=16, iterations_per_chunk=50, replay_size=2000, burn_in=200,
          batch_size=32, updates_per_iteration=2, target_update_period=30,
          learning_rate=1e-3, epsilon_decay_steps=1000, mlp_features=(16,), hidden=16,
          episode_length=5, eval_every=800, eval_episodes=16, checkpoint_every=1600)


def cfg(**changes) -> dqn.DQNConfig:
  return dqn.DQNConfig(**{**OV, **changes})


def resumed(out, **changes) -> dqn.DQNConfig:
  """The saved config of run `out` with `changes` (only RESUMABLE_FIELDS may change)."""
  return dataclasses.replace(runner.saved_config(out), **changes)


def _lines(path):
  return [json.loads(line) for line in open(path / 'metrics.jsonl')]


def _strip(rec):
  return {k: v for k, v in rec.items() if k not in ('time', 'steps_per_s')}


def _equal_trees(a, b):
  la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
  assert jax.tree.structure(a) == jax.tree.structure(b)
  return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb))


@pytest.fixture(scope='session')
def straight(tmp_path_factory):
  """An uninterrupted 3,200-step run with the replay saved."""
  out = tmp_path_factory.mktemp('straight')
  res = dqn.train(ENV, cfg(total_steps=3200, save_replay=True), out, progress=False)
  return out, res


def test_run_directory_logs_and_checkpoints(straight):
  out, res = straight
  assert res.env_steps == 3200 and not res.interrupted
  lines = _lines(out)
  assert [r['env_steps'] for r in lines] == [800, 1600, 2400, 3200]
  assert all('eval/success_rate' in r and 'train/loss' in r for r in lines)
  assert sorted(int(p.name) for p in (out / 'checkpoints' / 'last').iterdir()
                if p.name.isdigit()) == [1600, 3200]
  assert any(p.name.startswith('events') for p in (out / 'tb').iterdir())
  assert res.best['success_rate'] == max(r['eval/success_rate'] for r in lines)


def test_resume_is_bit_identical_with_saved_replay(straight, tmp_path):
  out_a, a = straight
  b1 = dqn.train(ENV, cfg(total_steps=1600, save_replay=True), tmp_path, progress=False)
  assert b1.env_steps == 1600
  b = dqn.train(ENV, resumed(tmp_path, total_steps=3200), tmp_path, resume=True,
                progress=False)
  assert b.env_steps == 3200
  assert _equal_trees(a.state, b.state)  # params, target, optimizer, buffer, envs, key
  assert [_strip(r) for r in _lines(out_a)] == [_strip(r) for r in _lines(tmp_path)]
  # TensorBoard drops an older file's events from a session start's step on: the new
  # run's from 0 (a used out_dir's old curves go), the resumed run's from the step
  # after the restored one (whose point, like its metrics.jsonl line, stays).
  assert _tb_session_starts(tmp_path / 'tb') == [0, 1601]


def _tb_session_starts(tb_dir):
  """The steps of the SessionLog.START events of `tb_dir`'s event files, in file order
  (TFRecord: length u64, crc u32, data, crc u32)."""
  import struct
  from tensorboardX.proto import event_pb2
  starts = []
  for f in sorted(tb_dir.iterdir()):
    data, i = f.read_bytes(), 0
    while i < len(data):
      (n,) = struct.unpack('<Q', data[i:i + 8])
      ev = event_pb2.Event.FromString(data[i + 12:i + 12 + n])
      i += 12 + n + 4
      if ev.HasField('session_log') and ev.session_log.status == event_pb2.SessionLog.START:
        starts.append(ev.step)
  return starts


def test_signal_finishes_the_chunk_saves_and_resume_continues(tmp_path):
  def interrupt(record, ts):
    if record['env_steps'] == 800:
      os.kill(os.getpid(), signal.SIGINT)

  before = signal.getsignal(signal.SIGINT)
  res = dqn.train(ENV, cfg(total_steps=2400, checkpoint_every=100000), tmp_path,
                  progress=False, callback=interrupt)
  assert res.interrupted and res.signalled and res.env_steps == 800
  assert signal.getsignal(signal.SIGINT) is before  # handler restored
  params, meta = dqn.load_policy(tmp_path, which='last')
  assert meta['env_steps'] == 800
  assert _equal_trees(params, res.state.params)
  res2 = dqn.train(ENV, out_dir=tmp_path, resume=True, progress=False)
  assert res2.env_steps == 2400 and not res2.interrupted and not res2.signalled
  assert [r['env_steps'] for r in _lines(tmp_path)] == [800, 1600, 2400]


def test_resume_without_replay_burns_in_again_and_truncates_metrics(tmp_path):
  first = dqn.train(ENV, cfg(total_steps=1600, burn_in=800, checkpoint_every=800), tmp_path,
                    progress=False)
  # Simulate a crash after the last checkpoint: a logged chunk beyond it, a line cut
  # mid-write, and an unfinished orbax save (a temporary directory).
  with open(tmp_path / 'metrics.jsonl', 'a') as f:
    f.write(json.dumps({'env_steps': 2400, 'train/loss': 1.0}) + '\n{"env_st')
  last = tmp_path / 'checkpoints' / 'last'
  shutil.copytree(last / '1600', last / '2400.orbax-checkpoint-tmp-1234')
  (last / '2400.orbax-checkpoint-tmp-1234' / 'commit_success.txt').unlink(missing_ok=True)
  res = dqn.train(ENV, resumed(tmp_path, total_steps=3200), tmp_path, resume=True,
                  progress=False)
  lines = _lines(tmp_path)
  assert [r['env_steps'] for r in lines] == [800, 1600, 2400, 3200]
  # Restored params/counters, but an empty buffer: the first chunk after resuming
  # spends its first burn_in steps acting only.
  assert lines[1]['train/learning_frac'] == 1.0
  assert lines[2]['train/learning_frac'] < 1.0
  assert lines[2]['updates'] > first.updates
  assert res.env_steps == 3200


def test_resume_guards(straight, tmp_path):
  out, _ = straight
  with pytest.raises(ConfigError, match='resume'):
    dqn.train(ENV, cfg(total_steps=3200), out, progress=False)
  saved = runner.saved_config(out)
  with pytest.raises(ConfigError, match='num_envs'):
    runner.check_resumable(saved, dataclasses.replace(saved, num_envs=32))
  runner.check_resumable(saved, dataclasses.replace(saved, total_steps=9600))
  shutil.copytree(out, tmp_path / 'run')
  with pytest.raises(CheckpointError, match='probe-action-reward'):
    dqn.train('probe-action-reward', resumed(out, total_steps=4000), tmp_path / 'run',
              resume=True, progress=False)


def test_no_evaluations_trains_the_same_and_loads_the_last_checkpoint(straight, tmp_path):
  """eval_episodes=0: no evaluation runs, no best checkpoint; the run's policy is its last
  checkpoint, the same parameters as the evaluated run's at that step (evaluations use
  their own keys and do not change training)."""
  out, res = straight
  res0 = dqn.train(ENV, cfg(total_steps=3200, eval_episodes=0), tmp_path, progress=False)
  lines = _lines(tmp_path)
  assert [r['env_steps'] for r in lines] == [800, 1600, 2400, 3200]
  assert not any(k.startswith('eval/') for r in lines for k in r)
  assert res0.best is None and res0.last_eval is None
  assert not (tmp_path / 'checkpoints' / 'best').exists() or not any(
      (tmp_path / 'checkpoints' / 'best').iterdir())
  params, meta = dqn.load_policy(tmp_path)
  assert meta['checkpoint'].endswith('last/3200')
  assert _equal_trees(params, res.state.params)
  assert [r['train/loss'] for r in lines] == [r['train/loss'] for r in _lines(out)]


def test_load_policy_and_greedy_policy(straight):
  out, res = straight
  params, meta = dqn.load_policy(out)
  assert meta['env_name'] == ENV and meta['num_actions'] == 2
  assert meta['obs_shape'] == [1] and meta['obs_dtype'] == 'float32'
  assert meta['checkpoint'].endswith(f"best/{res.best['env_steps']}")
  env = mjxnav.make(ENV)
  dqn.check_compatible(meta, env)
  policy = dqn.greedy_policy(params, meta)
  assert isinstance(policy, LowLevelPolicy)
  act = jax.jit(policy.act)
  obs = jnp.array([1.0])
  a, pstate = act(policy.init(jax.random.PRNGKey(0)), obs, jax.random.PRNGKey(1))
  assert a.dtype == jnp.int32 and a.shape == () and pstate == ()
  q = dqn.greedy_policy(params, meta).q_values(obs)
  assert int(a) == int(jnp.argmax(q))
  ev1 = dqn.evaluate_policy(env, out, 32, seed=3)
  ev2 = dqn.evaluate_policy(env, out, 32, seed=3)
  assert ev1 == ev2 and 0.0 <= ev1['success_rate'] <= 1.0


def test_eval_time_limit_argument_then_env_option_then_training(straight, monkeypatch):
  """`mjxnav eval --env-set episode_length=N` (the env's own limit) sets the
  evaluation's time limit, an explicit argument wins, else the training's."""
  from mjxnav.dqn import policy
  out, _ = straight
  limits = []
  real_evaluate = policy.make_evaluate
  def spy(env, apply_fn, episode_length, *args, **kwargs):
    limits.append(episode_length)
    return real_evaluate(env, apply_fn, episode_length, *args, **kwargs)
  monkeypatch.setattr(policy, 'make_evaluate', spy)
  env = mjxnav.make(ENV)
  own = mjxnav.make(ENV)
  own.config = type('C', (), {'episode_length': 9})()  # an env whose config sets a limit
  dqn.evaluate_policy(env, out, 4)                                       # trained: 5
  dqn.evaluate_policy(own, out, 4)
  dqn.evaluate_policy(own, out, 4, episode_length=3)
  assert limits == [5, 9, 3]


def test_load_policy_errors(straight, tmp_path):
  out, _ = straight
  with pytest.raises(CheckpointError, match='no checkpoint directory'):
    dqn.load_policy(tmp_path / 'nope')
  (tmp_path / 'empty').mkdir()
  with pytest.raises(CheckpointError, match='no finished checkpoint'):
    dqn.load_policy(tmp_path / 'empty')
  bad = tmp_path / 'corrupt'
  shutil.copytree(out, bad)
  for d in (bad / 'checkpoints').glob('*/*/params'):
    for f in d.rglob('*'):
      if f.is_file():
        f.write_bytes(b'garbage')
  with pytest.raises(CheckpointError, match='no checkpoint reads'):
    dqn.load_policy(bad)
  _, meta = dqn.load_policy(out)
  with pytest.raises(CheckpointError, match='actions'):
    dqn.check_compatible(meta, mjxnav.make('probe-pixel-corridor'))
  with pytest.raises(CheckpointError, match='obs'):
    dqn.evaluate_policy(mjxnav.make('probe-constant'), out, 4)


def test_best_by_ranks_success_first_or_return_first():
  # Hand-made evaluation records: (success, return) per evaluation, in order.
  evals = [(0.5, 900.0), (0.75, 1000.0), (0.625, 1500.0), (0.75, 1200.0), (0.75, 1200.0)]
  recs = [{'success_rate': s, 'return_mean': r, 'env_steps': i} for i, (s, r) in
          enumerate(evals)]
  def fold(best_by):
    best = None
    for r in recs:
      best = runner._better(best, r, best_by)
    return best['env_steps']
  assert fold('success') == 3   # 0.75 three times; the highest return of those; ties keep the first
  assert fold('return') == 2    # 1500 outranks any success rate


def test_eval_env_kwargs_are_recorded_and_checked(tmp_path, monkeypatch):
  make_train, seen = runner.make_train, {}
  def spy(env, config, mesh=None, eval_env=None):
    seen['eval_duration'] = getattr(eval_env, 'duration', None)
    return make_train(env, config, mesh, eval_env=eval_env)
  monkeypatch.setattr(runner, 'make_train', spy)
  with pytest.raises(ConfigError, match='not both'):
    dqn.train(ENV, cfg(), tmp_path / 'a', eval_env=mjxnav.make(ENV),
              eval_env_kwargs={'duration': (1, 1)}, progress=False)
  with pytest.raises(ConfigError, match='only to an env given by name'):
    dqn.train(mjxnav.make('probe-discount'), cfg(), tmp_path / 'b',
              eval_env_kwargs={'duration': (1, 1)}, progress=False)
  dqn.train('probe-discount', cfg(total_steps=800), tmp_path / 'c',
            env_kwargs={'duration': (3, 1)}, eval_env_kwargs={'duration': (2, 1)},
            progress=False)
  assert seen['eval_duration'] == (2, 1)   # the evaluations play the overridden env
  _, meta = dqn.load_policy(tmp_path / 'c')
  assert meta['env_kwargs'] == {'duration': [3, 1]}
  assert meta['eval_env_kwargs'] == {'duration': [2, 1]}
  # Resumed with other env options it would be another run: refused, before any step.
  for kw in ({'env_kwargs': {'duration': (2, 1)}, 'eval_env_kwargs': {'duration': (2, 1)}},
             {'env_kwargs': {'duration': (3, 1)}},
             {'env_kwargs': {'duration': (3, 1)}, 'eval_env_kwargs': {'duration': (1, 1)}}):
    with pytest.raises(ConfigError, match='trained with env options'):
      dqn.train('probe-discount', resumed(tmp_path / 'c', total_steps=1600), tmp_path / 'c',
                resume=True, progress=False, **kw)
  with pytest.raises(ConfigError, match="'best' or 'last'"):
    dqn.load_policy(tmp_path / 'c', which='lst')


def test_several_seeds_run_and_load_the_best_seed(tmp_path):
  res = dqn.train(ENV, cfg(total_steps=800, num_seeds=2), tmp_path, progress=False)
  rec = _lines(tmp_path)[-1]
  assert len(rec['eval/success_per_seed']) == 2
  params, meta = dqn.load_policy(tmp_path)
  assert meta['seed_index'] == res.best['seed']
  single = jax.tree.map(lambda x: x[meta['seed_index']], res.state.params)
  assert _equal_trees(params, single)
  dqn.greedy_policy(params, meta).act((), jnp.zeros(1), jax.random.PRNGKey(0))


def test_plot_draws_the_logged_curves_and_names_bad_input(straight, tmp_path):
  from mjxnav import cli, viz
  out, _ = straight
  rows = dqn.read_metrics(out)
  fig = viz.learning_curves([('a', rows)], ['eval/success_rate', 'train/loss'])
  (line,) = fig.axes[0].lines
  np.testing.assert_array_equal(line.get_xdata(), [r['env_steps'] for r in rows])
  np.testing.assert_allclose(line.get_ydata(), [r['eval/success_rate'] for r in rows])
  assert fig.axes[0].get_xlabel() == 'env steps'
  meta_fig = viz.learning_curves([('a', rows)], ['train/loss'], x_label='meta-steps')
  assert meta_fig.axes[0].get_xlabel() == 'meta-steps'
  # A line cut by a crash is skipped, not fatal.
  cut = tmp_path / 'cut'
  cut.mkdir()
  text = (out / 'metrics.jsonl').read_text()
  (cut / 'metrics.jsonl').write_text(text + text.splitlines()[0][:20])
  assert len(dqn.read_metrics(cut)) == len(rows)
  png = tmp_path / 'curves.png'
  assert cli.main(['plot', str(out), str(cut), '--out', str(png)]) == 0
  assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
  assert cli.main(['plot', str(tmp_path / 'nope'), '--out', str(png)]) == 2
  assert cli.main(['plot', str(out), '--metrics', 'eval/nope', '--out', str(png)]) == 2
  assert cli.main(['plot', str(out), '--labels', 'x', 'y', '--out', str(png)]) == 2
