"""Several devices and several processes, on CPU.

The multi-device parts run in subprocesses with XLA_FLAGS=
--xla_force_host_platform_device_count=4 (the rest of the suite keeps its one CPU
device): `python tests/test_scaling.py WORKER OUT_DIR` runs one of the `_worker_*`
functions below, which assert themselves. The two-process test starts two
`mjxnav train --distributed` processes (2 CPU devices each) on localhost.

What "the same learning result from the same seed on 1, 2 and 4 devices" means here:
  - exactly equal: the initial state (env states by global env index, params, key),
    and everything up to the first gradient update (acting, env steps, the replay
    contents), because every random draw per env is made for all envs alike;
  - exactly equal: one gradient of the same global batch split over 4 devices (the
    summed per-device gradients equal the single-device gradient);
  - within tolerance only: the trained result. Each device samples B/n transitions from
    its own envs' replay, a different (stratified) sample than one device drawing B,
    so the params differ after the first update; the probe's learned Q-values must
    still match Q* (and each other) within 0.1, and greedy evaluation must succeed.
  - parameters are identical, bit for bit, on every device after training.
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mjxnav import baselines, dqn, evaluation, hier
ROOT = Path(__file__).resolve().parents[1]
ENV = 'probe-obs-action'
# Like tests/test_runner.py's run (16 envs x 50 iterations = 800 env steps per chunk).
OV = ['num_envs=16', 'iterations_per_chunk=50', 'replay_size=2000', 'burn_in=200',
      'batch_size=32', 'updates_per_iteration=2', 'target_update_period=30',
      'learning_rate=1e-3', 'epsilon_decay_steps=1000', 'mlp_features=16', 'hidden=16',
      'episode_length=5', 'eval_every=800', 'eval_episodes=16', 'checkpoint_every=1600']
RUN = OV + ['total_steps=2400', 'save_replay=true']


def _cfg(*extra):
  """The DQNConfig the CLI builds from `--set` of OV (and `extra`)."""
  from mjxnav import config as config_lib
  return config_lib.apply_overrides(dqn.DQNConfig(), OV + list(extra))


def _resumed(out, **changes):
  import dataclasses
  from mjxnav.dqn import runner
  return dataclasses.replace(runner.saved_config(out), **changes)
# A learner of the probe: chunk 1 (50 iterations) is all burn-in, then 6 x 100 updates.
PROBE = dict(total_steps=10**6, num_envs=32, iterations_per_chunk=50, replay_size=3200,
             burn_in=32 * 51, batch_size=64, updates_per_iteration=2,
             target_update_period=50, learning_rate=3e-3, epsilon_decay_steps=1600,
             epsilon_end=0.1, mlp_features=(32,), hidden=32, episode_length=8)
Q_STAR = [[-1.0, 1.0], [1.0, -1.0]]  # Q*(obs=+1, .), Q*(obs=-1, .)


def _env(devices: int, cache: bool = True) -> dict:
  env = {k: v for k, v in os.environ.items()
         if not k.startswith(('JAX_COORDINATOR', 'JAX_NUM_PROCESSES', 'JAX_PROCESS_ID'))}
  env.update(JAX_PLATFORMS='cpu', PYTHONUNBUFFERED='1',
             XLA_FLAGS=f'--xla_force_host_platform_device_count={devices}',
             PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [env.get('PYTHONPATH')] if p]))
  if cache:
    env.update(JAX_COMPILATION_CACHE_DIR=str(ROOT / '.jax_cache'),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS='1')
  return env


def _kill(procs):
  for p in procs:
    if p.poll() is None:
      os.killpg(p.pid, signal.SIGKILL)  # its own session: only what it started
    p.wait()


def _communicate(procs, timeout):
  """Waits for all (bounded), then kills what is left; returns [(rc, out, err)]."""
  deadline = time.monotonic() + timeout
  res = []
  try:
    for p in procs:
      try:
        out, err = p.communicate(timeout=max(deadline - time.monotonic(), 1))
      except subprocess.TimeoutExpired:
        _kill(procs)
        out, err = p.communicate()
        res.append((None, out, err))
        continue
      res.append((p.returncode, out, err))
  finally:
    _kill(procs)
  return res


def _worker(name: str, out_dir: Path, timeout: float = 300):
  p = subprocess.Popen([sys.executable, str(Path(__file__)), name, str(out_dir)], cwd=ROOT,
                       env=_env(4), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True, start_new_session=True)
  (rc, out, err), = _communicate([p], timeout)
  assert rc == 0, f'worker {name} failed (rc={rc}):\n{out[-3000:]}\n{err[-6000:]}'
  return json.loads((out_dir / f'{name}.json').read_text())


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(('127.0.0.1', 0))
    return s.getsockname()[1]


def _launch(argvs, devices_each: int, cwd: Path, timeout: float):
  """Starts one `mjxnav` process per argv as a jax.distributed job on localhost."""
  port = _free_port()
  procs = []
  try:
    for i, argv in enumerate(argvs):
      env = _env(devices_each, cache=False)
      env.update(JAX_COORDINATOR_ADDRESS=f'127.0.0.1:{port}',
                 JAX_NUM_PROCESSES=str(len(argvs)), JAX_PROCESS_ID=str(i))
      procs.append(subprocess.Popen([sys.executable, '-m', 'mjxnav.cli', *argv], cwd=cwd,
                                    env=env, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True,
                                    start_new_session=True))
  except BaseException:
    _kill(procs)
    raise
  return _communicate(procs, timeout)


def _train_argv(out, overrides):
  argv = ['train', '--env', ENV, '--out', str(out), '--no-progress', '--distributed']
  for o in overrides:
    argv += ['--set', o]
  return argv


# --------------------------------------------------------------------- in-process

def test_config_must_divide_by_the_device_count():
  from mjxnav import dqn
  from mjxnav.errors import ConfigError
  dqn.DQNConfig(num_envs=32, batch_size=64).check_devices(4)
  with pytest.raises(ConfigError, match=r'num_envs \(30\).*devices \(4\).*num_envs=32'):
    dqn.DQNConfig(num_envs=30, batch_size=64).check_devices(4)
  with pytest.raises(ConfigError, match=r'batch_size \(66\).*batch_size=68'):
    dqn.DQNConfig(num_envs=32, batch_size=66).check_devices(4)


def test_distributed_environment_variables(monkeypatch):
  from mjxnav import distributed
  from mjxnav.errors import ConfigError
  for k in ('JAX_COORDINATOR_ADDRESS', 'JAX_NUM_PROCESSES', 'JAX_PROCESS_ID'):
    monkeypatch.delenv(k, raising=False)
  assert not distributed.requested_by_env()
  monkeypatch.setenv('JAX_COORDINATOR_ADDRESS', '127.0.0.1:1')
  monkeypatch.setenv('JAX_NUM_PROCESSES', '2')
  assert distributed.requested_by_env()
  with pytest.raises(ConfigError, match='missing JAX_PROCESS_ID'):
    distributed.initialize()
  monkeypatch.setenv('JAX_PROCESS_ID', 'x')
  with pytest.raises(ConfigError, match='JAX_PROCESS_ID must be an integer'):
    distributed.initialize()
  monkeypatch.setenv('JAX_PROCESS_ID', '2')
  with pytest.raises(ConfigError, match=r'in \[0, 2\)'):
    distributed.initialize()
  monkeypatch.setenv('JAX_NUM_PROCESSES', '1')
  assert not distributed.requested_by_env()
  # One process: the agreement helpers are the identity, no collective.
  assert distributed.any_process(True) and not distributed.any_process(False)
  distributed.check_same({'a': 1})


# --------------------------------------------------------------- forced 4 devices

def test_same_learning_on_1_2_4_devices(tmp_path):
  """See the module docstring; the checks are in `_worker_devices`."""
  res = _worker('devices', tmp_path)
  for n, q in res['q'].items():  # (also asserted in the worker)
    np.testing.assert_allclose(q, Q_STAR, atol=0.1, err_msg=f'{n} devices')


@pytest.fixture(scope='session')
def four_device_run(tmp_path_factory):
  """`_worker_runner`: runs, resumes and loads on 4 devices; its uninterrupted run is
  the reference of the two-process run."""
  out = tmp_path_factory.mktemp('four')
  return out, _worker('runner', out)


def test_runner_checkpoints_resume_and_load_on_4_devices(four_device_run):
  _, res = four_device_run
  assert res['resume_bit_identical'] and res['two_device_resume_learned_at_once']


# --------------------------------------------------------------- two processes

def test_two_process_distributed_run_matches_one_process(four_device_run, tmp_path):
  """2 processes x 2 CPU devices = the 4 devices of the single-process reference run:
  the same sharding, keys and sums, so the same params (up to summation order)."""
  import jax
  ref_dir, _ = four_device_run
  out = tmp_path / 'run'
  res = _launch([_train_argv(out, RUN)] * 2, devices_each=2, cwd=ROOT, timeout=240)
  for i, (rc, o, e) in enumerate(res):
    assert rc == 0, f'process {i} (rc={rc}):\n{o[-2000:]}\n{e[-4000:]}'
    assert 'trained 2,400 env steps' in o
  # Logs from process 0 only: one line per chunk, not two.
  lines = [json.loads(line) for line in open(out / 'metrics.jsonl')]
  assert [r['env_steps'] for r in lines] == [800, 1600, 2400]
  ref = [json.loads(line) for line in open(ref_dir / 'straight' / 'metrics.jsonl')]
  for a, b in zip(lines, ref):
    assert a['eval/success_rate'] == b['eval/success_rate']
    np.testing.assert_allclose(a['train/loss'], b['train/loss'], rtol=1e-3, atol=1e-6)
  # Checkpoints (orbax, both processes' shards) restore onto this process' 1 device.
  got, meta = dqn.load_policy(out, which='last')
  want, _ = dqn.load_policy(ref_dir / 'straight', which='last')
  assert meta['num_processes'] == 2 and meta['num_devices'] == 4
  for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-5)
  # ... and so does the whole state with the replay: resuming learns at once.
  resumed = dqn.train(ENV, _resumed(out, total_steps=3200), out, resume=True, progress=False)
  assert resumed.env_steps == 3200
  assert json.loads((out / 'metrics.jsonl').read_text().splitlines()[-1])[
      'train/learning_frac'] == 1.0


def test_two_processes_with_different_configs_fail_clearly(tmp_path):
  argvs = [_train_argv(tmp_path / 'run', RUN),
           _train_argv(tmp_path / 'run', RUN + ['learning_rate=2e-3'])]
  res = _launch(argvs, devices_each=1, cwd=ROOT, timeout=120)
  for i, (rc, o, e) in enumerate(res):
    assert rc == 2, f'process {i} (rc={rc}):\n{o[-2000:]}\n{e[-4000:]}'
    assert 'different configurations' in e and 'learning_rate=0.002' in e, e[-2000:]
  assert not (tmp_path / 'run' / 'metrics.jsonl').exists()


# ------------------------------------------------------------------------ workers

def _equal_trees(a, b):
  import jax
  return (jax.tree.structure(a) == jax.tree.structure(b) and
          all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
              for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b))))


def _replicated_on_every_device(tree):
  import jax
  for x in jax.tree.leaves(tree):
    shards = [np.asarray(s.data) for s in x.addressable_shards]
    assert x.sharding.is_fully_replicated, x.sharding
    assert all(np.array_equal(shards[0], s) for s in shards[1:])
  return True


def _worker_devices(out: Path):
  import jax
  import jax.numpy as jnp
  from jax.sharding import PartitionSpec as P
  import mjxnav
  from mjxnav import distributed, dqn, hier
  from mjxnav.distributed import AXIS
  from mjxnav.errors import ConfigError
  assert jax.device_count() == 4
  env = mjxnav.make(ENV)
  cfg = dqn.DQNConfig(**PROBE)

  # Clear errors.
  try:
    dqn.make_train(env, dqn.DQNConfig(**{**PROBE, 'num_envs': 30}))
    raise AssertionError('no ConfigError')
  except ConfigError as e:
    assert 'num_envs=32' in str(e), e

  obs = jnp.array([[1.0], [-1.0]])
  runs = {}
  for n in (1, 2, 4):
    trainer = dqn.make_train(env, cfg, mesh=distributed.make_mesh(n))
    assert trainer.num_devices == n
    ts = trainer.init(jax.random.PRNGKey(0))
    init = jax.device_get(ts)
    ts, m = trainer.run_chunk(ts)
    assert float(m['learning_frac']) == 0.0  # all burn-in
    burn = jax.device_get(ts), jax.device_get(m)
    # The env rows and the replay are split: each device holds num_envs / n.
    for x in (ts.env_state.obs, ts.buffer_state.experience['obs']):
      assert {s.data.shape[0] for s in x.addressable_shards} == {32 // n}
      assert len(x.sharding.device_set) == n
    for _ in range(6):
      ts, m = trainer.run_chunk(ts)
    assert float(m['learning_frac']) == 1.0 and float(m['updates']) == 600
    _replicated_on_every_device((ts.params, ts.target_params, ts.opt_state, ts.key))
    q = np.asarray(trainer.policy_q(ts.params, obs))
    np.testing.assert_allclose(q, Q_STAR, atol=0.1, err_msg=f'{n} devices')
    ev = jax.device_get(trainer.evaluate(ts.params, jax.random.PRNGKey(1), 30))
    assert ev['return_mean'] == 1.0, (n, ev)  # the right action for every obs
    # Evaluation shards its episodes: the same 30 episodes (30 does not divide by 4)
    # on every device count. A policy that always takes action 1 gets +-1 by obs.
    always_1 = lambda p, o: jnp.concatenate([jnp.zeros_like(o), jnp.ones_like(o)], -1)
    ev0 = jax.jit(dqn.make_evaluate(trainer.eval_env, always_1, trainer.episode_length,
                                    trainer.mesh), static_argnums=2)({}, jax.random.PRNGKey(2), 30)
    runs[n] = dict(init=init, burn=burn, q=q, ev0=jax.device_get(ev0))

  for n in (2, 4):
    assert _equal_trees(runs[1]['init'], runs[n]['init']), n
    assert _equal_trees(runs[1]['burn'][0], runs[n]['burn'][0]), n  # buffer, envs, ..
    for k, v in runs[1]['burn'][1].items():
      np.testing.assert_allclose(runs[n]['burn'][1][k], v, rtol=1e-6, err_msg=k)
    np.testing.assert_allclose(runs[n]['q'], runs[1]['q'], atol=0.1)
    for k, v in runs[1]['ev0'].items():  # (sums over shards: float order only)
      np.testing.assert_allclose(runs[n]['ev0'][k], v, rtol=1e-6, err_msg=k)
  assert -1.0 < runs[1]['ev0']['return_mean'] < 1.0, runs[1]['ev0']  # non-trivial

  # One gradient: a global batch split over 4 devices, per-device gradients summed,
  # equals the single-device gradient; shards hold different numbers of valid
  # samples, so averaging per-device means would not.
  net = dqn.make_network(cfg, 2, 1)
  k = jax.random.split(jax.random.PRNGKey(3), 8)
  params = net.init(k[0], jnp.zeros((1, 1)))
  target = jax.tree.map(lambda x: x + 0.1, params)
  B = 64
  valid = (jnp.arange(B) % 16 < jnp.repeat(jnp.array([2, 8, 12, 16]), 16)).astype(jnp.float32)
  batch = dqn.Transitions(
      obs=jax.random.normal(k[1], (B, 1)), action=jax.random.randint(k[2], (B,), 0, 2),
      ret=jax.random.normal(k[3], (B,)), boot_discount=jax.random.uniform(k[4], (B,)),
      next_obs=jax.random.normal(k[5], (B, 1)), valid=valid)
  grad = jax.value_and_grad(dqn.dqn_loss, has_aux=True)
  want = grad(params, target, batch, net.apply, 1.0)

  def shard(b):
    return jax.lax.psum(grad(params, target, b, net.apply, 1.0, AXIS), AXIS)

  mesh = distributed.make_mesh(4)
  got = jax.jit(distributed.shard_map(shard, mesh, in_specs=(P(AXIS),), out_specs=P()))(batch)
  for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-7)
  per = [grad(params, target, jax.tree.map(lambda x: x[i * 16:(i + 1) * 16], batch),
              net.apply, 1.0)[0][0] for i in range(4)]
  assert abs(float(np.mean(per)) - float(want[0][0])) > 1e-3

  # evaluation.make_evaluator sweeps shard their episodes too: the same episodes.
  sys.path.insert(0, str(ROOT / 'tests'))
  from test_hier import RegionProbe
  meta = hier.MetaEnv(RegionProbe(), [hier.ConstantPolicy(0, 'pi1'),
                                      hier.ConstantPolicy(1, 'pi2')], n_steps=3)
  selectors = {'random': lambda o, info, key: jax.random.randint(key, (), 0, 2),
               'hand-crafted': baselines.region_selector([0, 1])}
  sweeps = [evaluation.make_evaluator(meta, selectors, num_episodes=10, keep_traces=3,
                                mesh=distributed.make_mesh(n))(jax.random.PRNGKey(4))
            for n in (1, 4)]
  for name in selectors:
    a, b = sweeps[0][name], sweeps[1][name]
    for f in ('returns', 'success', 'length', 'collision', 'end_xy', 'end_active', 'trace_xy',
              'trace_active'):
      np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f'{name}.{f}')
  assert sweeps[0]['random'].returns.shape == (10,)
  assert len(set(sweeps[0]['random'].returns.tolist())) > 1
  # ... and so do the N sweeps.
  nsweeps = [evaluation.make_n_sweep(meta, selectors, [2, 4], num_episodes=10, keep_traces=3,
                               mesh=distributed.make_mesh(n))(jax.random.PRNGKey(4))
             for n in (1, 4)]
  for n_steps in (2, 4):
    for name in selectors:
      a, b = nsweeps[0][n_steps][name], nsweeps[1][n_steps][name]
      for f in ('returns', 'success', 'length', 'trace_active'):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f'N={n_steps} {name}.{f}')
  assert len(set(nsweeps[0][4]['random'].returns.tolist())) > 1
  # More traces asked for than there are episodes, 3 episodes over 2 devices (one
  # padding slot): the traces are the 3 episodes', none of the padding's.
  few = [evaluation.make_evaluator(meta, selectors, num_episodes=3, keep_traces=4,
                             mesh=distributed.make_mesh(n))(jax.random.PRNGKey(4)) for n in (1, 2)]
  for name in selectors:
    assert few[1][name].trace_xy.shape[0] == 3, name
    np.testing.assert_array_equal(few[1][name].trace_xy, few[0][name].trace_xy, err_msg=name)
  return {'q': {str(n): r['q'].tolist() for n, r in runs.items()}}


def _worker_runner(out: Path):
  import jax
  from jax.sharding import PartitionSpec as P
  import mjxnav
  from mjxnav import distributed
  from mjxnav.errors import ConfigError
  assert jax.device_count() == 4
  try:
    dqn.train(ENV, _cfg('num_envs=18'), out / 'bad', progress=False)
    raise AssertionError('no ConfigError')
  except ConfigError as e:
    assert 'num_envs=20' in str(e), e
  a = dqn.train(ENV, _cfg('total_steps=2400', 'save_replay=true'), out / 'straight', progress=False)
  assert a.env_steps == 2400 and a.trainer.num_devices == 4
  assert a.state.env_state.obs.sharding.spec == P(distributed.AXIS)
  _replicated_on_every_device(a.state.params)
  # Exact resume on 4 devices with the (sharded) replay saved.
  dqn.train(ENV, _cfg('total_steps=1600', 'save_replay=true'), out / 'resumed', progress=False)
  b = dqn.train(ENV, _resumed(out / 'resumed', total_steps=2400), out / 'resumed', resume=True,
                progress=False)
  strip = lambda path: [{k: v for k, v in json.loads(line).items()
                         if k not in ('time', 'steps_per_s')} for line in open(path)]
  same = (_equal_trees(jax.device_get(a.state), jax.device_get(b.state)) and
          strip(out / 'straight' / 'metrics.jsonl') == strip(out / 'resumed' / 'metrics.jsonl'))
  assert same
  # The 4-device checkpoint at 1600 resumes on 2 devices, replay and all.
  shutil.copytree(out / 'straight', out / 'two')
  shutil.rmtree(out / 'two' / 'checkpoints' / 'last' / '2400')
  c = dqn.train(ENV, out_dir=out / 'two', resume=True, progress=False,
                mesh=distributed.make_mesh(2))
  assert c.env_steps == 2400 and c.trainer.num_devices == 2
  assert len(c.state.buffer_state.experience['obs'].sharding.device_set) == 2
  learned_at_once = json.loads((out / 'two' / 'metrics.jsonl').read_text().splitlines()[-1])[
      'train/learning_frac'] == 1.0
  assert learned_at_once
  # load_policy puts the params on every device; evaluation runs sharded.
  params, meta = dqn.load_policy(out / 'straight')
  assert meta['num_devices'] == 4
  _replicated_on_every_device(params)
  assert len(jax.tree.leaves(params)[0].sharding.device_set) == 4
  ev = dqn.evaluate_policy(mjxnav.make(ENV), out / 'straight', 30, seed=3)
  assert 0.0 <= ev['success_rate'] <= 1.0
  return {'resume_bit_identical': same, 'two_device_resume_learned_at_once': learned_at_once}


if __name__ == '__main__':
  name, out_dir = sys.argv[1], Path(sys.argv[2])
  import jax
  if os.environ.get('JAX_COMPILATION_CACHE_DIR'):
    jax.config.update('jax_persistent_cache_min_entry_size_bytes', 0)
  import mjxnav._mjx  # noqa: F401  (quiet MJX import, as in conftest)
  result = globals()[f'_worker_{name}'](out_dir)
  (out_dir / f'{name}.json').write_text(json.dumps(result))
