"""The meta-env and selectors against hand-computed rollouts and the underlying env."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjxnav
from mjxnav import baselines, dqn, evaluation, hier
from mjxnav._mjx import mjx  # noqa: F401
from brax.envs import base as brax_base
from mjxnav.envs import turtlebot
from mjxnav.envs.base import NavEnv
from mjxnav.errors import ConfigError


class RegionProbe(NavEnv):
  """A corridor of `length` cells; cells < `boundary` are region 0, the rest region 1.

  Action a advances one cell (+1) when a equals the region, else crashes (-10, done).
  Reaching the end is success (done). Obs: float32 one-hot of the region, and x.
  """

  def __init__(self, length=12, boundary=6):
    self.length, self.boundary = length, boundary
    self.num_actions = 2
    self.episode_length = 3 * length

  def _obs(self, x):
    region = (x >= self.boundary).astype(jnp.int32)
    return jnp.array([1.0 - region, region, x / self.length], jnp.float32), region

  def reset(self, rng):
    x = jnp.zeros((), jnp.int32)
    obs, region = self._obs(x)
    zero = jnp.zeros((), jnp.float32)
    info = {'xy': jnp.stack([x, 0]).astype(jnp.float32), 'progress': zero, 'region': region,
            'success': zero, 'collision': zero, 'fault': zero, 'x': x}
    return brax_base.State(None, obs, zero, zero, {}, info)

  def step(self, state, action):
    x = state.info['x']
    _, region = self._obs(x)
    ok = action == region
    x2 = jnp.where(ok, x + 1, x)
    obs, region2 = self._obs(x2)
    success = (x2 >= self.length) & ok
    reward = jnp.where(ok, 1.0, -10.0)
    info = dict(state.info, x=x2, xy=jnp.stack([x2, 0]).astype(jnp.float32), region=region2,
                success=success.astype(jnp.float32), collision=(~ok).astype(jnp.float32),
                progress=(x2 / self.length).astype(jnp.float32))
    return state.replace(obs=obs, reward=reward, done=((~ok) | success).astype(jnp.float32),
                         info=info)

  observation_size = 3
  action_size = 1
  backend = 'none'


@dataclasses.dataclass(frozen=True)
class RandomTurtlePolicy:
  """Uniformly random Turtlebot actions from the policy key (checks key plumbing)."""
  name: str = 'random'

  def init(self, key):
    return jnp.zeros((), jnp.int32)  # counts its own steps

  def act(self, pstate, obs, key):
    return jax.random.randint(key, (), 0, 3), pstate + 1


@pytest.fixture(scope='session')
def probe_meta():
  env = RegionProbe()
  meta = hier.MetaEnv(env, [hier.ConstantPolicy(0, 'pi1'), hier.ConstantPolicy(1, 'pi2')], n_steps=3)
  return env, meta


def test_meta_step_sums_rewards_and_stops_after_done(probe_meta):
  env, meta = probe_meta
  s = meta.reset(jax.random.PRNGKey(0))
  s = meta.step(s, jnp.int32(0))  # x 0 -> 3 in region 0
  assert float(s.reward) == 3.0 and int(s.info['duration']) == 3 and s.done == 0
  s = meta.step(s, jnp.int32(1))  # wrong policy in region 0: crash on the first step
  assert float(s.reward) == -10.0 and int(s.info['duration']) == 1 and s.done == 1
  np.testing.assert_array_equal(np.asarray(s.info['trace']['alive']), [1, 0, 0])


def test_region_selector_is_perfect_on_the_probe(probe_meta):
  env, meta = probe_meta
  evaluate = evaluation.make_evaluator(meta, {
      'hand-crafted': baselines.region_selector([0, 1]),
      'pi1 alone': baselines.constant_selector(0),
      'pi2 alone': baselines.constant_selector(1)}, num_episodes=4)
  res = evaluate(jax.random.PRNGKey(0))
  assert np.all(res['hand-crafted'].success == 1)
  np.testing.assert_allclose(res['hand-crafted'].returns, 12.0)
  np.testing.assert_allclose(res['pi1 alone'].returns, 6 - 10)  # six cells, then a crash
  np.testing.assert_allclose(res['pi2 alone'].returns, -10)
  # The trace says which policy ran where: pi1 on cells 0-5, pi2 on 6-11.
  active = res['hand-crafted'].trace_active[0]
  np.testing.assert_array_equal(active[:12], [0] * 6 + [1] * 6)
  assert np.all(active[12:] == -1)
  # Where each ended, and what ran then: the goal (x = 12) under pi2; pi1 stopped at
  # the boundary (x = 6, progress 0.5); pi2 alone at the start.
  for name, x, policy in (('hand-crafted', 12, 1), ('pi1 alone', 6, 0), ('pi2 alone', 0, 1)):
    np.testing.assert_array_equal(res[name].end_xy, [[x, 0]] * 4, err_msg=name)
    np.testing.assert_allclose(res[name].end_progress, x / 12, err_msg=name)
    np.testing.assert_array_equal(res[name].end_active, policy, err_msg=name)


def test_n_sweep_is_one_compilation_and_matches_hand_computed_returns(probe_meta):
  """Region selector on the probe (boundary at cell 6): it decides at steps 0, N, 2N...
  from the region there, so N in {1, 2, 3, 6} switches exactly at the boundary (12
  cells, success), while N = 4, 5, 7 run pi1 into region 1 (cells 0-5, then a crash:
  6 - 10 = -4)."""
  env, meta = probe_meta
  ns = [1, 2, 3, 4, 5, 6, 7]
  evaluate = evaluation.make_n_sweep(meta, {'hand-crafted': baselines.region_selector([0, 1]),
                                      'pi2 alone': baselines.constant_selector(1)}, ns, num_episodes=3)
  res = evaluate(jax.random.PRNGKey(0))
  assert evaluate.jitted._cache_size() == 1
  for n in ns:
    r = res[n]['hand-crafted']
    want = 12.0 if n in (1, 2, 3, 6) else -4.0
    np.testing.assert_allclose(r.returns, want, err_msg=f'N={n}')
    np.testing.assert_array_equal(r.success, float(want > 0))
    np.testing.assert_allclose(r.length, 12 if want > 0 else 7)
    np.testing.assert_allclose(res[n]['pi2 alone'].returns, -10.0)
  active = res[4]['hand-crafted'].trace_active[0]
  np.testing.assert_array_equal(active[:8], [0] * 7 + [-1])  # pi1 for 7 steps, then over
  # ... its crash step (the 7th) into region 1 leaves it at the boundary, under pi1.
  np.testing.assert_array_equal(res[4]['hand-crafted'].end_xy, [[6, 0]] * 3)
  np.testing.assert_array_equal(res[4]['hand-crafted'].end_active, 0)
  np.testing.assert_allclose(res[6]['hand-crafted'].end_progress, 1.0)


def test_sweep_n_writes_paired_differences_within_each_n(probe_meta, monkeypatch, tmp_path):
  """`evaluation.sweep_n` on the probe (boundary at cell 6), with the region switcher
  as the learned row and pi2 alone as the sight row: learned scores 12 at N = 1 and
  -4 at N = 4 (see above), pi2 alone -10 at every N; so learned minus it is +22 with
  +100 points at N = 1, +6 with +0 points at N = 4."""
  _, meta = probe_meta
  monkeypatch.setattr(evaluation.sweeps, 'build', lambda *a, **kw: (
      meta, {evaluation.LEARNED: baselines.region_selector([0, 1]),
             evaluation.HANDCRAFTED_SIGHT: baselines.constant_selector(1),
             'pi1 alone': baselines.constant_selector(0)}, ['pi1', 'pi2']))
  rows = evaluation.sweep_n('probe', ['pi1', 'pi2'], None, str(tmp_path), [1, 4], episodes=3)['rows']
  got = {(r['n_steps'], r['policy']): r for r in rows}
  assert (1, 'pi1 alone') not in got  # not N-free: left out
  for n, diff, pts in ((1, 22.0, 1.0), (4, 6.0, 0.0)):
    d = got[(n, evaluation.HANDCRAFTED_SIGHT)]['paired_learned_minus']
    assert (d['return_diff'], d['success_diff'], d['only_b']) == (diff, pts, 0), n
  md = (tmp_path / 'sweep_n.md').read_text()
  assert (f'| 1 | {evaluation.HANDCRAFTED_SIGHT} | -10.0 ± 0.0 | 0.0% [0.0, 56.2] | '
          '+22.0 ± 0.0 / +100.0 ± 0.0 pts |') in md
  assert f'| 4 | {evaluation.HANDCRAFTED_SIGHT} | -10.0 ± 0.0 | 0.0% [0.0, 56.2] | +6.0 ± 0.0 / +0.0 ± 0.0 pts |' in md
  assert f'| 4 | {evaluation.LEARNED} | -4.0 ± 0.0 | 0.0% [0.0, 56.2] |  |' in md
  # Run again with the same settings: read back, not evaluated; the same files. With
  # another N value: evaluated again.
  # Read back, no policy is loaded either (`build` loads them).
  sweeps, builds = [], []
  make, build = evaluation.sweeps.make_n_sweep, evaluation.sweeps.build
  monkeypatch.setattr(evaluation.sweeps, 'make_n_sweep', lambda *a, **k: sweeps.append(a[2]) or make(*a, **k))
  monkeypatch.setattr(evaluation.sweeps, 'build', lambda *a, **k: builds.append(a) or build(*a, **k))
  again = evaluation.sweep_n('probe', ['pi1', 'pi2'], None, str(tmp_path), [1, 4], episodes=3)['rows']
  assert sweeps == [] and builds == [] and again == rows
  assert (tmp_path / 'sweep_n.md').read_text() == md
  evaluation.sweep_n('probe', ['pi1', 'pi2'], None, str(tmp_path), [1, 5], episodes=3)
  assert sweeps == [[1, 5]] and len(builds) == 1


def test_n_sweep_equals_the_meta_step_evaluator(probe_meta):
  """Step by step with N as data gives what `make_evaluator` gives on MetaEnv(N)."""
  env, meta = probe_meta
  # Reads the observation (x / length), so it decides from what it sees at pick time.
  late = lambda obs, info, key: (obs[2] >= 0.4).astype(jnp.int32)
  selectors = {'late switch': late, 'hand-crafted': baselines.region_selector([0, 1])}
  sweep = evaluation.make_n_sweep(meta, selectors, [2, 5], num_episodes=2)(jax.random.PRNGKey(3))
  for n in (2, 5):
    ref = evaluation.make_evaluator(hier.MetaEnv(env, meta.policies, n_steps=n), selectors,
                              num_episodes=2)(jax.random.PRNGKey(3))
    for name in selectors:
      a, b = sweep[n][name], ref[name]
      for field in ('returns', 'success', 'length', 'collision', 'end_xy', 'end_progress',
                    'end_active'):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), err_msg=f'{name} N={n}')
      t = b.trace_active.shape[1]  # the sweep runs the longest N's limit (40 > 36 at N=2)
      np.testing.assert_array_equal(a.trace_active[0, :t], b.trace_active[0])
  # 'late switch' at N=5 decides at x=0 and x=5 (obs 0.42 >= 0.4: pi2 too early): -10 + 5.
  np.testing.assert_allclose(sweep[5]['late switch'].returns, 5 - 10)


@pytest.fixture(scope='session')
def turtle_meta():
  env = mjxnav.make('turtlebot-tiny', obs='lidar')
  meta = hier.MetaEnv(env, [RandomTurtlePolicy('a'), RandomTurtlePolicy('b')], n_steps=4)
  return env, meta, jax.jit(meta.reset), jax.jit(meta.step)


def test_meta_step_equals_n_low_level_steps(turtle_meta):
  env, meta, reset, step = turtle_meta
  s = reset(jax.random.PRNGKey(1))
  out = step(s, jnp.int32(1))
  # The same rollout by hand: the policy keys are split as the meta-env splits them.
  _, key = jax.random.split(s.info['rng'])
  inner = s.pipeline_state
  total = 0.0
  lstep = jax.jit(env.step)
  act = jax.jit(meta.policies[1].act)
  for k in jax.random.split(key, meta.n_steps):
    a, _ = act(jnp.int32(0), inner.obs, k)
    inner = lstep(inner, a)
    total += float(inner.reward)
  assert float(out.reward) == pytest.approx(total)
  np.testing.assert_allclose(np.asarray(out.info['xy']), np.asarray(inner.info['xy']), atol=1e-4)
  # Only the active policy's state advanced (separate states: random policies' states are
  # plain counters of one structure, so the meta-env shares them unless told otherwise).
  assert int(out.info['duration']) == 4


def test_meta_step_is_one_compiled_scan(turtle_meta):
  env, meta, reset, step = turtle_meta
  s = reset(jax.random.PRNGKey(2))
  s1 = step(s, jnp.int32(0))
  step(s1, jnp.int32(1))
  assert step._cache_size() == 1  # no recompilation for another action or state
  jaxpr = jax.make_jaxpr(meta.step)(s, jnp.int32(0))
  scans = [e for e in jaxpr.jaxpr.eqns if e.primitive.name == 'scan']
  assert any(e.params['length'] == meta.n_steps for e in scans)


def test_bad_meta_configs():
  env = RegionProbe()
  with pytest.raises(ConfigError, match='N must be >= 1'):
    hier.MetaEnv(env, [hier.ConstantPolicy(0)], n_steps=0)
  with pytest.raises(ConfigError, match='at least one'):
    hier.MetaEnv(env, [], n_steps=2)

  @dataclasses.dataclass(frozen=True)
  class NeedsImage:
    name: str = 'needs-image'

    def init(self, key):
      return ()

    def act(self, pstate, obs, key):
      return jnp.argmax(obs.reshape(48, 64, 3).sum()), pstate

  with pytest.raises(ConfigError, match='cannot act on'):
    hier.MetaEnv(env, [NeedsImage()], n_steps=2)


def test_summary_intervals_by_hand():
  r = evaluation.EvalResult('x', np.array([1.0, 2.0, 3.0, 4.0]), np.array([1.0, 0.0, 1.0, 1.0]),
                      np.ones(4), np.array([0.0, 1.0, 0.0, 0.0]), np.zeros((4, 2)),
                      np.array([1.0, 0.5, 1.0, 1.0]), np.array([0, 1, 0, 0], np.int32),
                      np.zeros((1, 1, 2)), np.zeros((1, 1)), np.zeros((1, 1)))
  s = r.summary()
  assert s['return_mean'] == 2.5
  assert s['return_ci95'] == pytest.approx(1.96 * np.std([1, 2, 3, 4], ddof=1) / 2)
  assert s['success_rate'] == 0.75
  assert 0.3 < s['success_ci95_lo'] < 0.75 < s['success_ci95_hi'] <= 1.0
  assert s['return_mean_success'] == pytest.approx(8 / 3)  # episodes 0, 2, 3
  assert s['return_mean_failure'] == 2.0
  assert s['progress_mean'] == pytest.approx(3.5 / 4)
  assert r.summary(first=2)['return_mean_failure'] == 2.0
  assert r.summary(first=1)['return_mean_failure'] is None  # no failure among them
  # Episode 1 failed by a collision under policy 1.
  assert (s['collision_rate'], s['out_of_time_rate'], s['collisions_by_policy']) == (0.25, 0.0, [0, 1])
  ok_one = r.summary(first=1)
  assert (ok_one['collision_rate'], ok_one['out_of_time_rate'], ok_one['collisions_by_policy']) == (0.0, 0.0, [])
  timed_out = dataclasses.replace(r, collision=np.zeros(4)).summary()
  assert (timed_out['collision_rate'], timed_out['out_of_time_rate']) == (0.0, 0.25)


def test_success_interval_holds_the_rate_at_0_and_100_percent():
  """All successes in float32 (as the evaluator returns them): the Wilson interval
  is [n / (n + z^2), 1] and holds the rate (float32 arithmetic put its top at
  0.99999994, and the layout plot's error bars went negative); none: [0, ...]."""
  def result(success):
    n = len(success)
    return evaluation.EvalResult('x', np.zeros(n, np.float32), np.asarray(success, np.float32),
                           np.ones(n), np.zeros(n), np.zeros((n, 2)), np.zeros(n),
                           np.zeros(n, np.int32), np.zeros((1, 1, 2)), np.zeros((1, 1)),
                           np.zeros((1, 1)))
  for n in (6, 16, 21, 44):
    s = result(np.ones(n)).summary()
    assert s['success_rate'] == 1.0 and s['success_ci95_hi'] == 1.0, n
    assert s['success_ci95_lo'] == pytest.approx(n / (n + 1.96 ** 2), rel=1e-12), n
  for n in (11, 22, 44):
    s = result(np.zeros(n)).summary()
    assert s['success_rate'] == 0.0 and s['success_ci95_lo'] == 0.0, n
    assert s['success_ci95_hi'] == pytest.approx(1.96 ** 2 / (n + 1.96 ** 2), rel=1e-12), n


def _result(name, returns, success):
  """An `EvalResult` with these returns and successes (other fields filler)."""
  n = len(returns)
  return evaluation.EvalResult(name, np.array(returns, float), np.array(success, float), np.ones(n),
                         np.zeros(n), np.zeros((n, 2)), np.zeros(n), np.zeros(n, np.int32),
                         np.zeros((1, 1, 2)), np.zeros((1, 1)), np.zeros((1, 1)))


def test_paired_difference_by_hand():
  # Two rows whose episodes move together: each row's own interval is wide, the
  # differences' is not.
  a = _result('a', [100, 200, 300, 400], [1, 1, 0, 1])
  b = _result('b', [90, 190, 290, 390], [1, 0, 0, 0])
  d = evaluation.paired_difference(a, b)
  assert d['return_diff'] == 10.0 and d['return_diff_ci95'] == 0.0
  assert d['success_diff'] == 0.5  # per episode: 0, 1, 0, 1
  assert d['success_diff_ci95'] == pytest.approx(1.96 * np.std([0, 1, 0, 1], ddof=1) / 2)
  assert (d['only_a'], d['only_b']) == (2, 0)
  assert a.summary()['return_ci95'] > 100
  table = evaluation.format_paired({'a': a, 'b': b}, 'a')
  assert '| b | +10.0 ± 0.0 | +50.0 ± 56.6 | 2 / 0 |' in table
  with pytest.raises(ConfigError, match='same episodes'):
    evaluation.paired_difference(a, _result('c', [1.0], [0]))


def test_pooled_paired_differences_equal_those_of_all_the_episodes():
  """`pool_paired` over the summaries of three disjoint sets of episodes (sizes 2, 9,
  40, means apart) against `paired_difference` over their concatenation."""
  rng = np.random.default_rng(0)
  sets, pieces = [], []
  for n, shift in ((2, 50.0), (9, -20.0), (40, 5.0)):
    a = _result('a', rng.normal(100 + shift, 30, n), rng.random(n) < 0.6)
    b = _result('b', rng.normal(90, 30, n), rng.random(n) < 0.4)
    sets.append(evaluation.paired_difference(a, b))
    pieces.append((a, b))
  whole = evaluation.paired_difference(evaluation.concat_results([a for a, _ in pieces]),
                                 evaluation.concat_results([b for _, b in pieces]))
  pooled = evaluation.pool_paired(sets)
  assert pooled.keys() == whole.keys()
  for k, v in whole.items():
    assert pooled[k] == pytest.approx(v, rel=1e-12, abs=1e-12), k
  with pytest.raises(ConfigError, match='two or more episodes'):
    evaluation.pool_paired([evaluation.paired_difference(_result('a', [1.0], [1]), _result('b', [0.0], [0]))])


def _layout_sweeps(monkeypatch, tmp_path, runs, **kw):
  """Probe layout sweeps into tmp_path/NAME for each (NAME, course seeds, options)."""
  monkeypatch.setattr(evaluation.sweeps, 'build', _layout_probe_build([]))
  base = dict(episodes=3, env_kwargs={'obs': 'x'}, n_steps=1)
  for name, seeds, options in runs:
    evaluation.sweep_layouts('probe', ['pi1', 'pi2'], None, str(tmp_path / name), seeds,
                             **{**base, **options})
  return evaluation


def test_combining_layout_runs_gives_the_one_run_table(monkeypatch, tmp_path):
  """Layouts 1 and 3 swept in two runs, then `combine_layouts`, give the table, paired
  differences (pooled and across layouts) and settings record of one run over both;
  runs of another episode count, or a directory without a sweep, are refused."""
  evaluation = _layout_sweeps(monkeypatch, tmp_path, [('one', [1, 3], {}), ('a', [1], {}), ('b', [3], {}),
                                                      ('c', [5], {'episodes': 4})])
  got = evaluation.combine_layouts(str(tmp_path / 'ab'), [str(tmp_path / 'a'), str(tmp_path / 'b')],
                                   'probe')
  one = json.loads((tmp_path / 'one' / 'sweep_layouts_paired.json').read_text())
  both = json.loads((tmp_path / 'ab' / 'sweep_layouts_paired.json').read_text())
  assert both['course_seeds'] == [1, 3] and both['across_layouts'] == one['across_layouts']
  for name, d in one['pooled'].items():   # e.g. pi1 alone: +16.0 +- 0.88 (see above)
    assert both['pooled'][name] == pytest.approx(d, abs=1e-12), name
  assert got['paired_pooled'] == both['pooled']
  for name in ('sweep_layouts.json', 'sweep_layouts.md', 'sweep_layouts_settings.json'):
    assert (tmp_path / 'ab' / name).read_text() == (tmp_path / 'one' / name).read_text(), name
  with pytest.raises(ConfigError, match='different episodes'):
    evaluation.combine_layouts(str(tmp_path / 'x'), [str(tmp_path / 'a'), str(tmp_path / 'c')], 'probe')
  (tmp_path / 'c' / 'sweep_layouts_settings.json').unlink()   # as an older sweep: the rows tell
  with pytest.raises(ConfigError, match='same episode count'):
    evaluation.combine_layouts(str(tmp_path / 'x'), [str(tmp_path / 'a'), str(tmp_path / 'c')], 'probe')
  with pytest.raises(ConfigError, match='no sweep_layouts.json'):
    evaluation.combine_layouts(str(tmp_path / 'x'), [str(tmp_path / 'a'), str(tmp_path / 'none')], 'probe')


def test_combine_layouts_refuses_runs_of_other_episodes_or_n(monkeypatch, tmp_path, capsys):
  """Runs of another episode seed or N are not the same samples: refused, by the
  library and by `mjxnav combine-layouts` (exit 2); a run without a settings record
  (an older sweep) combines with a note, and the combination then records none."""
  from mjxnav import cli
  evaluation = _layout_sweeps(monkeypatch, tmp_path, [('one', [1, 3], {}), ('a', [1], {}), ('b', [3], {}),
                                                      ('d', [5], {'seed': 1}), ('e', [5], {'n_steps': 2})])
  with pytest.raises(ConfigError, match='different seed'):
    evaluation.combine_layouts(str(tmp_path / 'x'), [str(tmp_path / 'a'), str(tmp_path / 'd')], 'probe')
  with pytest.raises(ConfigError, match='different n_steps'):
    evaluation.combine_layouts(str(tmp_path / 'x'), [str(tmp_path / 'e'), str(tmp_path / 'b')], 'probe')
  capsys.readouterr()
  # The command line; the table's title names the env the runs recorded.
  ab = ['combine-layouts', str(tmp_path / 'a'), str(tmp_path / 'b'), '--out', str(tmp_path / 'ab')]
  assert cli.main(ab[:3] + [str(tmp_path / 'e')] + ab[3:]) == 2
  assert 'different n_steps' in capsys.readouterr().err
  assert cli.main(ab) == 0
  assert '2 layouts (1, 3) from 2 runs' in capsys.readouterr().out
  assert (tmp_path / 'ab' / 'sweep_layouts.md').read_text() == (tmp_path / 'one' / 'sweep_layouts.md').read_text()
  assert (tmp_path / 'ab' / 'sweep_layouts_settings.json').exists()
  # Into the same --out, whose record from the checked combination must then go.
  (tmp_path / 'b' / 'sweep_layouts_settings.json').unlink()
  evaluation.combine_layouts(str(tmp_path / 'ab'), [str(tmp_path / 'a'), str(tmp_path / 'b')], 'probe')
  assert 'records no sweep_layouts_settings.json' in capsys.readouterr().out
  assert (tmp_path / 'ab' / 'sweep_layouts.md').read_text() == (tmp_path / 'one' / 'sweep_layouts.md').read_text()
  assert not (tmp_path / 'ab' / 'sweep_layouts_settings.json').exists()


def test_meta_dqn_learns_to_pick_the_right_policy_per_region(probe_meta):
  """On the probe each region has one right policy: the meta-DQN must learn both."""
  from mjxnav import dqn
  env, meta = probe_meta
  cfg = dqn.DQNConfig(total_steps=6_400, num_envs=32, iterations_per_chunk=50, replay_size=4_096,
                      burn_in=256, batch_size=64, updates_per_iteration=2,
                      target_update_period=50, epsilon_decay_steps=2_000, epsilon_end=0.1,
                      learning_rate=1e-3, mlp_features=(32,), hidden=32,
                      discount_mode='smdp', discount=0.9)
  trainer = dqn.make_train(meta, cfg)
  ts = trainer.init(jax.random.PRNGKey(0))
  for _ in range(4):
    ts, _ = trainer.run_chunk(ts)
  # Meta decisions happen at cells 0, 3 (region 0) and 6, 9 (region 1).
  obs = jnp.stack([env._obs(jnp.int32(x))[0] for x in (0, 3, 6, 9)])
  choice = np.asarray(jnp.argmax(trainer.policy_q(ts.params, obs), -1))
  np.testing.assert_array_equal(choice, [0, 0, 1, 1])
  res = evaluation.make_evaluator(meta, {'learned': hier.greedy_selector(trainer.network.apply, ts.params)},
                            num_episodes=8)(jax.random.PRNGKey(1))
  assert np.all(res['learned'].success == 1)


def _layout_probe_build(seen: list, stop_at: int | None = None):
  """An `evaluation.build` stand-in: a probe whose region boundary moves with the
  course seed; the learned and hand-crafted rows are both the region switcher. It
  raises KeyboardInterrupt when asked for layout `stop_at`."""

  def build(env_name, low, n_steps, meta_dir, single=None, env_kwargs=None, **kw):
    if env_kwargs['course_seed'] == stop_at:
      raise KeyboardInterrupt
    seen.append(env_kwargs['course_seed'])
    env = RegionProbe(boundary=4 + env_kwargs['course_seed'])
    meta = hier.MetaEnv(env, [hier.ConstantPolicy(0, 'pi1'), hier.ConstantPolicy(1, 'pi2')], n_steps)
    return meta, {evaluation.LEARNED: baselines.region_selector([0, 1]),
                  evaluation.HANDCRAFTED: baselines.region_selector([0, 1]),
                  'pi1 alone': baselines.constant_selector(0)}, ['pi1', 'pi2']
  return build


def test_layout_sweep_evaluates_each_layout(monkeypatch, tmp_path):
  """`sweep_layouts` builds one env per course seed (here a probe whose region
  boundary moves with the seed) and tabulates each: pi1 alone runs to the boundary,
  then crashes (boundary - 10); the region switcher crosses all 12 cells."""
  seen = []
  monkeypatch.setattr(evaluation.sweeps, 'build', _layout_probe_build(seen))
  out = evaluation.sweep_layouts('probe', ['pi1', 'pi2'], None, str(tmp_path), [1, 3],
                                 episodes=3, env_kwargs={'obs': 'x'}, n_steps=1)
  assert seen == [1, 3]
  got = {(r['course_seed'], r['policy']): r for r in out['rows']}
  for seed in (1, 3):
    assert got[(seed, evaluation.HANDCRAFTED)]['return_mean'] == 12.0
    assert got[(seed, evaluation.HANDCRAFTED)]['success_rate'] == 1.0
    assert got[(seed, 'pi1 alone')]['return_mean'] == (4 + seed) - 10
  md = (tmp_path / 'sweep_layouts.md').read_text()
  assert '| pi1 alone | -5.0 ± 0.0 / 0.0% | -3.0 ± 0.0 / 0.0% | -4.0 | 0.0% |' in md
  # The learned row (the region switcher again) minus pi1 alone: 12 - (-5) = 17 on
  # layout 1, 12 - (-3) = 15 on layout 3; pooled, six differences 17, 17, 17, 15, 15,
  # 15: mean 16, sample sd sqrt(6/5), 95% CI 1.96 sqrt(6/5) / sqrt(6) = 0.88.
  assert got[(1, 'pi1 alone')]['paired_learned_minus']['return_diff'] == 17.0
  assert got[(3, 'pi1 alone')]['paired_learned_minus']['only_a'] == 3
  assert 'paired_learned_minus' not in got[(1, evaluation.LEARNED)]
  pooled = out['paired_pooled']['pi1 alone']
  assert pooled['episodes'] == 6 and pooled['return_diff'] == 16.0
  np.testing.assert_allclose(pooled['return_diff_ci95'], 1.96 * np.sqrt(6 / 5) / np.sqrt(6))
  assert pooled['success_diff'] == 1.0 and pooled['only_a'] == 6 and pooled['only_b'] == 0
  assert ('| pi1 alone | +17.0 ± 0.0 / +100.0 ± 0.0 pts | +15.0 ± 0.0 / +100.0 ± 0.0 pts | '
          '+16.0 ± 0.9 / +100.0 ± 0.0 pts |') in md
  assert f'| {evaluation.HANDCRAFTED} | +0.0 ± 0.0 / +0.0 ± 0.0 pts |' in md
  assert (tmp_path / 'sweep_layouts.png').stat().st_size > 0
  saved = json.loads((tmp_path / 'sweep_layouts_paired.json').read_text())
  assert saved['pooled'] == out['paired_pooled'] and saved['course_seeds'] == [1, 3]
  # With the layouts as the samples: differences 17 and 15, mean 16, sample sd sqrt(2),
  # 95% half-width t(0.975, 1 df) sqrt(2) / sqrt(2) = 12.706; success +1 on both.
  across = saved['across_layouts']['pi1 alone']
  assert across['layouts'] == 2 and across['return_diff'] == 16.0
  np.testing.assert_allclose(across['return_diff_ci95'], 12.7062, atol=1e-3)
  assert across['success_diff'] == 1.0 and across['success_diff_ci95'] == 0.0
  assert across['layouts_ahead_in_success'] == 2
  assert '| +16.0 ± 0.9 / +100.0 ± 0.0 pts | +16.0 ± 12.7 / +100.0 ± 0.0 pts, ahead on 2 of 2 |' in md
  with pytest.raises(ConfigError, match='repeat'):
    evaluation.sweep_layouts('probe', ['pi1'], None, str(tmp_path), [2, 2])


def test_an_interrupted_layout_sweep_keeps_the_layouts_it_finished(monkeypatch, tmp_path):
  """Ctrl-C during layout 3 leaves layout 1's rows and paired differences on disk."""
  seen = []
  monkeypatch.setattr(evaluation.sweeps, 'build', _layout_probe_build(seen, stop_at=3))
  with pytest.raises(KeyboardInterrupt):
    evaluation.sweep_layouts('probe', ['pi1', 'pi2'], None, str(tmp_path), [1, 3],
                             episodes=3, env_kwargs={'obs': 'x'}, n_steps=1)
  assert seen == [1]
  rows = json.loads((tmp_path / 'sweep_layouts.json').read_text())
  assert {r['course_seed'] for r in rows} == {1}
  assert {r['policy']: r['return_mean'] for r in rows}['pi1 alone'] == -5.0
  saved = json.loads((tmp_path / 'sweep_layouts_paired.json').read_text())
  assert saved['course_seeds'] == [1] and 'across_layouts' not in saved  # one layout: no spread
  assert saved['pooled']['pi1 alone']['return_diff'] == 17.0   # 12 - (-5), as above
  assert '| pi1 alone | -5.0 ± 0.0 / 0.0% | -5.0 | 0.0% |' in (tmp_path / 'sweep_layouts.md').read_text()


def test_a_layout_sweep_run_again_evaluates_only_what_it_lacks(monkeypatch, tmp_path, capsys):
  """Interrupted during layout 3, then run again with layouts 1, 3: only layout 3 is
  evaluated, and the files equal those of one uninterrupted run. Other settings, or an
  unreadable layout file, evaluate again."""
  evaluated = []
  make = evaluation.make_evaluator

  def counting(meta, selectors, episodes, **kw):
    evaluated.append((meta.env.boundary, episodes))
    return make(meta, selectors, episodes, **kw)
  monkeypatch.setattr(evaluation.sweeps, 'make_evaluator', counting)
  kw = dict(episodes=3, env_kwargs={'obs': 'x'}, n_steps=1)
  monkeypatch.setattr(evaluation.sweeps, 'build', _layout_probe_build([], stop_at=3))
  with pytest.raises(KeyboardInterrupt):
    evaluation.sweep_layouts('probe', ['pi1', 'pi2'], None, str(tmp_path / 'a'), [1, 3], **kw)
  assert evaluated == [(5, 3)] and (tmp_path / 'a' / 'layouts' / 'layout1.npz').exists()
  built = []
  monkeypatch.setattr(evaluation.sweeps, 'build', _layout_probe_build(built))
  monkeypatch.setattr(evaluation.sweeps, '_course_env', lambda name, kw: RegionProbe(boundary=4 + kw['course_seed']))
  again = evaluation.sweep_layouts('probe', ['pi1', 'pi2'], None, str(tmp_path / 'a'), [1, 3], **kw)
  assert evaluated == [(5, 3), (7, 3)]             # layout 3 only (boundary 4 + seed)
  assert built == [3]                              # layout 1 read back loads no policy
  assert 'layout 1: evaluated before' in capsys.readouterr().out
  once = evaluation.sweep_layouts('probe', ['pi1', 'pi2'], None, str(tmp_path / 'b'), [1, 3], **kw)
  assert again['rows'] == once['rows'] and again['paired_pooled'] == once['paired_pooled']
  for name in ('sweep_layouts.json', 'sweep_layouts.md', 'sweep_layouts_paired.json'):
    assert (tmp_path / 'a' / name).read_text() == (tmp_path / 'b' / name).read_text(), name
  # More episodes are other results: layout 1 is evaluated again, and replaced.
  del evaluated[:]
  evaluation.sweep_layouts('probe', ['pi1', 'pi2'], None, str(tmp_path / 'a'), [1], **{**kw, 'episodes': 4})
  assert evaluated == [(5, 4)]
  # A truncated file is evaluated again, with a note, and gives the same rows.
  cache = tmp_path / 'b' / 'layouts' / 'layout1.npz'
  cache.write_bytes(cache.read_bytes()[:100])
  del evaluated[:]
  redone = evaluation.sweep_layouts('probe', ['pi1', 'pi2'], None, str(tmp_path / 'b'), [1, 3], **kw)
  assert evaluated == [(5, 3)] and 'could not read' in capsys.readouterr().out
  assert redone['rows'] == once['rows']


def test_a_cached_layout_is_keyed_by_checkpoint_contents_not_paths(tmp_path):
  """The same run copied elsewhere (a fresh clone) keys the same layouts; one changed
  checkpoint byte (a retrained run) or settings file does not."""
  import shutil
  run = tmp_path / 'a'
  (run / 'checkpoints' / 'best' / '7').mkdir(parents=True)
  (run / 'meta_env.json').write_text('{"n_steps": 2}')
  (run / 'metrics.jsonl').write_text('{}')
  weights = run / 'checkpoints' / 'best' / '7' / 'params'
  weights.write_bytes(bytes(range(256)))
  copy = tmp_path / 'b'
  shutil.copytree(run, copy)
  (copy / 'metrics.jsonl').write_text('{"more": 1}')   # logs are not the policy
  assert evaluation.fingerprint(str(run)) == evaluation.fingerprint(str(copy))
  weights.write_bytes(bytes(range(255)) + b'x')
  assert evaluation.fingerprint(str(run)) != evaluation.fingerprint(str(copy))
  before = evaluation.fingerprint(str(copy))
  (copy / 'meta_env.json').write_text('{"n_steps": 3}')  # settings are part of the policy
  assert evaluation.fingerprint(str(copy)) != before
  assert evaluation.fingerprint('pi1') == 'pi1' and evaluation.fingerprint(None) is None
  # A checkpoint directory given itself (`load_policy` takes RUN/checkpoints/best):
  # keyed by its files too, not by an empty digest shared by every such directory.
  best = lambda d: evaluation.fingerprint(str(d / 'checkpoints' / 'best'))
  (tmp_path / 'empty').mkdir()
  assert best(run) != best(copy) and best(run) != evaluation.fingerprint(str(tmp_path / 'empty'))
  weights.write_bytes((copy / 'checkpoints' / 'best' / '7' / 'params').read_bytes())
  assert best(run) == best(copy)


def test_eval_env_options_are_the_meta_policys_with_env_set_on_top():
  """The table plays the meta-policy's training env options (reward, camera...) with
  --env-set's on top; from the course's start (no random starts) on its layout (no
  training pool), unless --env-set says otherwise."""
  spec = hier.MetaSpec('turtlebot-tiny', low=('pi',), env_kwargs={
      'width': 16, 'episode_length': 300, 'random_start_fraction': 0.9, 'layout_pool': [0, 3]})
  assert evaluation.eval_env_kwargs(spec, None) == {'width': 16, 'episode_length': 300}
  assert evaluation.eval_env_kwargs(spec, {'course_seed': 3, 'width': 32}) == {
      'width': 32, 'episode_length': 300, 'course_seed': 3}
  assert evaluation.eval_env_kwargs(spec, {'random_start_fraction': 0.5})[
      'random_start_fraction'] == 0.5
  assert evaluation.eval_env_kwargs(None, {'course_seed': 3}) == {'course_seed': 3}


def test_a_subset_of_the_table_plays_the_same_episodes():
  """`policies=` keeps rows by short name, in the table's order; a kept row's
  episodes are those of the full table (episode i has key i under every selector)."""
  env = RegionProbe()
  meta = hier.MetaEnv(env, [hier.ConstantPolicy(0, 'pi1'), hier.ConstantPolicy(1, 'pi2')], 3)
  # A coin-flip selector: its episodes differ from key to key, so they match the full
  # table's only if each episode gets the same key in both.
  coin = lambda obs, info, k: jax.random.bernoulli(k).astype(jnp.int32)
  full = {evaluation.HANDCRAFTED: baselines.region_selector([0, 1]), 'coin alone': coin,
          'pi1 alone': baselines.constant_selector(0), 'pi2 alone': baselines.constant_selector(1)}
  part = evaluation.keep_policies(full, ['pi2', 'coin', 'region'])
  assert list(part) == [evaluation.HANDCRAFTED, 'coin alone', 'pi2 alone']
  a = evaluation.make_evaluator(meta, full, 16)(jax.random.PRNGKey(2))
  b = evaluation.make_evaluator(meta, part, 16)(jax.random.PRNGKey(2))
  assert len(set(np.asarray(a['coin alone'].returns).tolist())) > 1
  for name in part:
    np.testing.assert_array_equal(a[name].returns, b[name].returns)
    np.testing.assert_array_equal(a[name].end_xy, b[name].end_xy)
  assert evaluation.keep_policies(full, None) is full
  with pytest.raises(ConfigError, match='unknown policies sight; this table has: region, coin, pi1, pi2'):
    evaluation.keep_policies(full, ['sight'])


def test_a_physics_row_is_the_same_whichever_rows_share_the_call():
  """Each row plays its episodes as one batch of its own, so its physics rounds the
  same with or without other rows beside it (one vmap over rows and episodes together
  made the batch size, and so the rounding of `mjx.step`, depend on the row count)."""
  # A cheap Turtlebot: few rays and one physics substep keep the two compilations short.
  env = mjxnav.make('turtlebot-tiny', obs='lidar', lidar_rays=8, n_substeps=1)
  meta = hier.MetaEnv(env, [RandomTurtlePolicy('a'), RandomTurtlePolicy('b')], n_steps=4)
  rows = {'a alone': baselines.constant_selector(0), 'b alone': baselines.constant_selector(1)}
  full = evaluation.make_evaluator(meta, rows, 8, max_meta_steps=12, keep_traces=8)(jax.random.PRNGKey(4))
  part = evaluation.make_evaluator(meta, {'a alone': rows['a alone']}, 8, max_meta_steps=12,
                             keep_traces=8)(jax.random.PRNGKey(4))
  xy = np.asarray(part['a alone'].trace_xy)
  assert np.abs(xy - xy[:, :1]).max() > 0.05  # the robots did move
  np.testing.assert_array_equal(full['a alone'].trace_xy, xy)
  np.testing.assert_array_equal(full['a alone'].returns, part['a alone'].returns)


class _ProbeCourse:
  """What eval-table's course plots need of a course, for `RegionProbe` (x in cells)."""
  length = 12.0
  walls = np.array([[6.0, 0.0, 0.0, 6.0, 0.5, 0.1]])  # one box along the corridor

  def region_spans(self):
    return [(0.0, 6.0, 0), (6.0, 12.0, 1)]

  def draw(self, ax, show_centreline=True):
    ax.set_xlim(-0.5, 12.5)


def test_eval_table_writes_where_episodes_end(monkeypatch, tmp_path):
  """The blocks table and episodes.npz by hand: the switcher crosses both blocks, pi1
  alone stops at the boundary (x = 6, the second block's start), pi2 alone at x = 0."""
  env = RegionProbe()
  env.course = _ProbeCourse()
  meta = hier.MetaEnv(env, [hier.ConstantPolicy(0, 'pi1'), hier.ConstantPolicy(1, 'pi2')], 3)
  selectors = {evaluation.HANDCRAFTED: baselines.region_selector([0, 1]),
               'pi1 alone': baselines.constant_selector(0), 'pi2 alone': baselines.constant_selector(1)}
  monkeypatch.setattr(evaluation.sweeps, 'build', lambda *a, **k: (meta, selectors, ['pi1', 'pi2']))
  rec = evaluation.eval_table('probe', ['pi1', 'pi2'], None, str(tmp_path), n_steps=3,
                              episodes=3, table_episodes=2, video=False)
  assert rec['reached'] == {evaluation.HANDCRAFTED: {'dark 1': 1.0, 'goal': 1.0},
                            'pi1 alone': {'dark 1': 1.0, 'goal': 0.0},
                            'pi2 alone': {'dark 1': 0.0, 'goal': 0.0}}
  md = (tmp_path / 'table.md').read_text()
  assert '| pi1 alone | 100.0 | 0.0 |' in md and '| pi2 alone | 0.0 | 0.0 |' in md
  ep = np.load(tmp_path / 'episodes.npz')
  assert list(ep['policies']) == list(selectors)
  np.testing.assert_array_equal(ep['end_xy'][:, :, 0], [[12] * 3, [6] * 3, [0] * 3])
  np.testing.assert_array_equal(ep['end_active'], [[1] * 3, [0] * 3, [1] * 3])
  np.testing.assert_array_equal(ep['returns'], [[12] * 3, [-4] * 3, [-10] * 3])
  assert (tmp_path / 'episode_ends.png').stat().st_size > 0


def test_episode_ends_marks_how_each_failed_episode_ended():
  """Five episodes by hand: one success (not drawn), pi1 collides at x = 2, pi2
  collides at x = 8 and runs out of time twice at x = 9: each behaviour's crosses and
  rings at those ends, counted in the legend; `decorate` draws on every map."""
  from mjxnav import viz
  drawn = []
  ends = [('learned', np.array([[12, 0], [2, 0], [8, 0], [9, 0], [9, 1]], float),
           np.array([1.0, 2 / 12, 8 / 12, 0.75, 0.75]), np.array([1, 0, 0, 0, 0]),
           np.array([0, 0, 1, 1, 1]), np.array([0, 1, 1, 0, 0]))]
  fig = viz.episode_ends(_ProbeCourse(), ends, ['pi1', 'pi2'], decorate=drawn.append)
  ax = fig.axes[1]
  assert drawn == [ax]
  marks = {c.get_label(): np.asarray(c.get_offsets()).tolist() for c in ax.collections}
  assert marks == {'pi1: 1 collided': [[2, 0]], 'pi2: 1 collided': [[8, 0]],
                   'pi2: 2 out of time': [[9, 0], [9, 1]]}
  assert [t.get_text() for t in ax.get_legend().get_texts()] == list(marks)
  assert ax.get_title() == 'learned\n1 of 5 reached the goal'


def test_eval_table_run_again_reads_its_episodes_back(monkeypatch, tmp_path, capsys):
  """Run again into the same --out with the same settings (say, after a layout sweep
  behind it was interrupted), the table is not evaluated again and its files are the
  same; other settings (more episodes, a longer episode cap) evaluate again."""
  env = RegionProbe()
  meta = hier.MetaEnv(env, [hier.ConstantPolicy(0, 'pi1'), hier.ConstantPolicy(1, 'pi2')], 3)
  selectors = {evaluation.HANDCRAFTED: baselines.region_selector([0, 1]),
               'pi1 alone': baselines.constant_selector(0)}
  monkeypatch.setattr(evaluation.sweeps, 'build', lambda *a, **k: (meta, selectors, ['pi1', 'pi2']))
  evaluated = []
  make = evaluation.make_evaluator

  def counting(meta, selectors, episodes, **kw):
    evaluated.append(episodes)
    return make(meta, selectors, episodes, **kw)
  monkeypatch.setattr(evaluation.sweeps, 'make_evaluator', counting)
  kw = dict(n_steps=3, episodes=3, table_episodes=2, video=False)
  first = evaluation.eval_table('probe', ['pi1', 'pi2'], None, str(tmp_path), **kw)
  files = {n: (tmp_path / n).read_bytes() for n in ('table.md', 'episodes.npz')}
  again = evaluation.eval_table('probe', ['pi1', 'pi2'], None, str(tmp_path), **kw)
  assert evaluated == [3] and 'evaluated before' in capsys.readouterr().out
  assert again['results'] == first['results'] and 'read_back_from' in again
  assert {n: (tmp_path / n).read_bytes() for n in files} == files
  evaluation.eval_table('probe', ['pi1', 'pi2'], None, str(tmp_path), **{**kw, 'episodes': 4})
  evaluation.eval_table('probe', ['pi1', 'pi2'], None, str(tmp_path), **{**kw, 'episodes': 4},
                        max_meta_steps=2)
  assert evaluated == [3, 4, 4]
  # An episodes.npz without a key (an older version's) is evaluated again.
  evaluation.write_episodes(make(meta, selectors, 3)(jax.random.PRNGKey(0)),
                            tmp_path / 'episodes.npz')
  evaluation.eval_table('probe', ['pi1', 'pi2'], None, str(tmp_path), **kw)
  assert evaluated == [3, 4, 4, 3]


def test_a_table_read_back_names_its_rows_as_they_are_named_now(monkeypatch, tmp_path):
  """The cache's key holds the policies, not the row names: episodes written when a
  lone policy's row was named 'pi1 alone' read back under the name it has now."""
  env = RegionProbe()
  meta = hier.MetaEnv(env, [hier.ConstantPolicy(0, 'pi1')], 3)
  named = {'names': ['pi1']}
  monkeypatch.setattr(evaluation.sweeps, 'build', lambda *a, **k: (
      meta, {f'{named["names"][0]} alone': baselines.constant_selector(0)}, named['names']))
  kw = dict(n_steps=3, episodes=3, table_episodes=2, video=False)
  first = evaluation.eval_table('probe', ['runs/x/brick'], None, str(tmp_path), **kw)
  assert list(first['results']) == ['pi1 alone']
  named['names'] = ['brick']
  again = evaluation.eval_table('probe', ['runs/x/brick'], None, str(tmp_path), **kw)
  assert 'read_back_from' in again and list(again['results']) == ['brick alone']
  assert again['results']['brick alone'] == first['results']['pi1 alone']
  assert '| brick alone |' in (tmp_path / 'table.md').read_text()


def test_low_level_run_directories_resolve_from_anywhere(tmp_path, monkeypatch):
  """meta_env.json stores low-level run directories as given to train-meta, relative
  to the repo root for the shipped pi1 and pi2; from another working directory they
  still resolve to the shipped ones, and names and existing paths are left as they are."""
  from pathlib import Path
  from mjxnav.app import demo
  shipped = demo.shipped_policies()
  monkeypatch.chdir(tmp_path)
  assert evaluation.resolve_run_dir('mjxnav/assets/turtlebot/pi1') == str(Path(shipped[0]).resolve())
  assert evaluation.resolve_run_dir('fast') == 'fast'
  (tmp_path / 'mjxnav' / 'assets' / 'turtlebot' / 'pi1').mkdir(parents=True)
  assert evaluation.resolve_run_dir('mjxnav/assets/turtlebot/pi1') == 'mjxnav/assets/turtlebot/pi1'


def test_shipped_meta_policy_loads_and_never_starts_with_pi2():
  """The shipped meta-policy (package data) loads from any working directory with the
  shipped pi1, pi2 and single policy its meta_env.json names, and at the course's start
  (a brick corridor, where pi2 alone crashes within ~10 steps) it never picks pi2."""
  from pathlib import Path
  from mjxnav.app import demo
  spec = evaluation.read_meta_spec(str(demo.SHIPPED_META))
  low = [Path(evaluation.resolve_run_dir(d)).resolve() for d in spec.low]
  assert low == [Path(d).resolve() for d in demo.shipped_policies() + [str(demo.SHIPPED_SINGLE)]]
  assert spec.n_steps == 2 and spec.policy_names == ('pi1', 'pi2', 'compound')
  params, info = dqn.load_policy(str(demo.SHIPPED_META))
  assert info['num_actions'] == 3 and tuple(info['obs_shape']) == (48, 64, 3)
  env = mjxnav.make(spec.env)
  state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 8))
  net = dqn.greedy_policy(params, info).network
  q = np.asarray(jax.jit(lambda o: net.apply(params, o))(state.obs))
  assert (q.argmax(-1) != 1).all(), q


def test_a_single_policy_the_meta_policy_sequences_is_played_once():
  """Where the single compound policy is also one of the low-level policies (the shipped
  meta-policy sequences pi1, pi2 and it), `build` loads it once, however its path is
  written: its row is the single policy's and plays the same episodes as when it is
  loaded apart, it has no 'alone' row, and the maps call it 'compound'."""
  from mjxnav.app import demo
  pi1, pi2 = demo.shipped_policies()
  single = str(demo.SHIPPED_SINGLE)
  shared, rows, names = evaluation.build(
      'turtlebot-tiny-compound', [pi1, pi2, 'mjxnav/assets/turtlebot/single'], 2, None,
      single=single)
  assert shared.num_actions == 3 and names == ['pi1', 'pi2', 'compound']
  assert list(rows)[-3:] == [evaluation.SINGLE, 'pi1 alone', 'pi2 alone']
  apart, rows_apart, names_apart = evaluation.build(
      'turtlebot-tiny-compound', [pi1, pi2], 2, None, single=single, policies=['single'])
  assert apart.num_actions == 3 and names_apart == ['pi1', 'pi2', 'compound']
  key = jax.random.PRNGKey(3)
  a = evaluation.make_evaluator(shared, {evaluation.SINGLE: rows[evaluation.SINGLE]}, 4,
                                max_meta_steps=30)(key)[evaluation.SINGLE]
  b = evaluation.make_evaluator(apart, rows_apart, 4, max_meta_steps=30)(key)[evaluation.SINGLE]
  assert (a.end_active == 2).all() and (b.end_active == 2).all()
  assert a.length.max() > 20  # it drove
  np.testing.assert_array_equal(a.returns, b.returns)
  np.testing.assert_array_equal(a.end_xy, b.end_xy)


def test_an_eval_meta_env_reuses_the_loaded_low_level_policies(monkeypatch):
  """`rebuild_meta_env` (train-meta's --eval-env-set) builds the env with the new
  options on top of the training ones and reuses the DQN policies already loaded (the
  same objects, not read again from disk); options that change what the policies see
  raise."""
  from mjxnav.app import demo
  from mjxnav.errors import ConfigError
  meta = evaluation.build_meta_env(hier.MetaSpec(
      'turtlebot-tiny-compound', low=tuple(demo.shipped_policies()), n_steps=2,
      env_kwargs={'random_start_fraction': 0.5, 'course_seed': 3}))
  loads = []
  monkeypatch.setattr(dqn, 'load_policy', lambda *a, **k: loads.append(a))
  ev = evaluation.rebuild_meta_env(meta, {'random_start_fraction': 0.0})
  assert loads == []
  assert all(a is b for a, b in zip(ev.policies, meta.policies)) and ev.n_steps == 2
  assert ev.env.unwrapped.config.random_start_fraction == 0.0
  assert ev.env.unwrapped.config.course_seed == 3
  assert ev.spec == dataclasses.replace(
      meta.spec, env_kwargs={'random_start_fraction': 0.0, 'course_seed': 3})
  with pytest.raises(ConfigError, match='observation'):
    evaluation.rebuild_meta_env(meta, {'width': 16, 'height': 12})
  # Named policies (the hexapod's gaits, no checkpoint) rebuild with the env: the same
  # gaits on the new options.
  gaits = evaluation.build_meta_env(hier.MetaSpec('hexapod-terrain', low=('fast', 'high'), n_steps=10))
  ev = evaluation.rebuild_meta_env(gaits, {'reset_noise': 0.0})
  assert [p.name for p in ev.policies] == ['fast', 'high'] and ev.policies == gaits.policies
  assert ev.env.unwrapped.config.reset_noise == 0.0 != gaits.env.unwrapped.config.reset_noise


def test_a_table_of_one_low_level_policy_has_no_switcher_rows():
  """With one low-level policy there is nothing to hand a region over to: the table
  is that policy alone (the sight switcher read table[1] and raised IndexError)."""
  from mjxnav.app import demo
  meta, selectors, names = evaluation.build('turtlebot-tiny-compound', demo.shipped_policies()[:1], 2, None)
  assert list(selectors) == ['pi1 alone'] and names == ['pi1']
  assert meta.env.unwrapped.config.obs == 'rgb'  # the sight switcher's case


def test_eval_table_sweeps_play_sweep_episodes(monkeypatch, tmp_path):
  """`eval-table --sweep-episodes E` sets the episodes of the N sweep and of the layout
  sweep; without it they play --episodes, at most 512."""
  from mjxnav import cli, evaluation
  calls = []
  monkeypatch.setattr(evaluation, 'eval_table', lambda *a, **k: {'files': []})
  for name in ('sweep_n', 'sweep_layouts'):
    monkeypatch.setattr(evaluation, name, lambda *a, name=name, **k: calls.append((name, k['episodes'])))
  base = ['eval-table', '--env', 'turtlebot-tiny-compound', '--low', 'x', '--out', str(tmp_path),
          '--sweep-n', '1', '2', '--course-seeds', '1', '2']
  assert cli.main(base + ['--sweep-episodes', '3']) == 0
  assert cli.main(base + ['--episodes', '2000']) == 0
  assert cli.main(base + ['--episodes', '100']) == 0
  assert calls == [('sweep_n', 3), ('sweep_layouts', 3), ('sweep_n', 512), ('sweep_layouts', 512),
                   ('sweep_n', 100), ('sweep_layouts', 100)]


def test_policy_names_positional_for_a_meta_policy_own_for_one_alone():
  """pi1, pi2 name the meta-policy's choices in order; a policy played alone keeps its run
  directory's name (a lone --low runs/x/pi2 is 'pi2 alone', not 'pi1 alone'); the
  robot's own policies and given names are kept."""
  policy_names = evaluation.policy_names
  env = mjxnav.make('hexapod-terrain')
  assert policy_names(None, ['runs/a', 'runs/b']) == ['pi1', 'pi2']
  assert policy_names(None, ['runs/x/pi2/']) == ['pi2']
  assert policy_names(None, ['runs/a'], single='runs/s') == ['a', 'compound']
  assert policy_names(None, ['runs/a', 'runs/b'], names=['u', 'v']) == ['u', 'v']
  assert policy_names(env, ['fast', 'runs/b']) == ['fast', 'pi2']
  assert policy_names(env, ['high']) == ['high']
