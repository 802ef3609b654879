"""Numerical faults in real MJX: a state that blows up to inf/NaN ends its episode, the
env resets on the next step, the fault is counted, and nothing of it reaches the
replay buffer's values or the gradients; params stay finite.

The blow-up is provoked on purpose: `probe-spring` with stiffness 1e6 at a 0.01 s
timestep is 10x past symplectic Euler's stability limit, so a push grows ~100x per
physics step and overflows to inf, then NaN, within one 25-substep control step.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjxnav
from mjxnav import dqn
from mjxnav._mjx import mujoco
from mjxnav.envs import base, wrappers

UNSTABLE = dict(stiffness=1e6)


def _c_first_fault(m, ctrl, steps):
  """C MuJoCo (float64): the first physics step whose |qvel| > 1e3 or is not finite."""
  d = mujoco.MjData(m)
  d.ctrl[:] = ctrl
  for i in range(1, steps + 1):
    mujoco.mj_step(m, d)
    if not np.isfinite(d.qvel).all() or np.abs(d.qvel).max() > base.MAX_FINITE_QVEL:
      return i
  return None


def test_blow_up_step_matches_c_mujoco():
  env = mjxnav.make('probe-spring', **UNSTABLE)
  # The push grows ~(dt^2 k) = 100x per step from v1 = dt * F / m = 0.01: step 4.
  assert _c_first_fault(env.mj_model, 1.0, 25) == 4
  assert base.first_fault(env.mjx_model, 25, ctrl=1.0) == 4
  stable = mjxnav.make('probe-spring')
  assert _c_first_fault(stable.mj_model, 1.0, 500) is None
  assert base.first_fault(stable.mjx_model, 500, ctrl=1.0) is None


@pytest.fixture(scope='session')
def spring_step():
  env = mjxnav.make('probe-spring', **UNSTABLE)
  wrapped = wrappers.wrap_for_training(env, 10)
  return env, jax.jit(wrapped.reset), jax.jit(wrapped.step)


def test_fault_ends_the_episode_and_the_env_resets_next_step(spring_step):
  env, reset, step = spring_step
  s = reset(jax.random.PRNGKey(0))
  first_obs = np.asarray(s.obs)
  for _ in range(2):  # holding: the spring stays exactly at rest
    s = step(s, jnp.int32(0))
    assert float(s.done) == 0 and float(s.info['fault']) == 0
  s = step(s, jnp.int32(1))  # the push: inf, then NaN, inside this control step
  assert not np.isfinite(np.asarray(s.pipeline_state.qvel)).all()  # the raw MJX state
  assert float(s.info['fault']) == 1 and float(s.done) == 1
  assert float(s.info['truncation']) == 0  # terminal, not a time limit
  assert np.isfinite(np.asarray(s.obs)).all() and np.all(np.asarray(s.obs) == 0)
  assert float(s.reward) == 0
  info = {k: v for k, v in s.info.items() if k not in ('first_state', 'rng')}
  for v in jax.tree.leaves(info):
    assert np.isfinite(np.asarray(v, np.float64)).all()
  s = step(s, jnp.int32(0))  # next step: reset to the episode's first state
  assert float(s.info['reset_step']) == 1 and float(s.info['fault']) == 0
  assert float(s.done) == 0
  np.testing.assert_array_equal(np.asarray(s.obs), first_obs)
  assert np.isfinite(np.asarray(s.pipeline_state.qvel)).all()


def test_nan_injected_at_a_chosen_step():
  env = mjxnav.make('probe-spring', nan_at_step=3)
  step = jax.jit(wrappers.wrap_for_training(env, 10).step)
  s = jax.jit(wrappers.wrap_for_training(env, 10).reset)(jax.random.PRNGKey(0))
  faults = []
  for _ in range(10):
    s = step(s, jnp.int32(1))
    faults.append(float(s.info['fault']))
    assert np.isfinite(np.asarray(s.obs)).all()
  # Steps 0-3 of each episode, the fault on step 3, one reset step: period 5.
  assert faults == [0, 0, 0, 1, 0, 0, 0, 0, 1, 0]


def test_turtlebot_nan_state_is_a_fault_with_clean_outputs(tiny):
  env, reset, step = tiny
  s = reset(jax.random.PRNGKey(0))
  bad = s.replace(pipeline_state=s.pipeline_state.replace(
      qvel=s.pipeline_state.qvel.at[0].set(jnp.nan)))
  out = step(bad, jnp.int32(0))
  assert float(out.info['fault']) == 1 and float(out.done) == 1
  assert float(out.info['collision']) == 0 and float(out.info['success']) == 0
  assert np.isfinite(np.asarray(out.obs)).all() and float(out.reward) == 0
  for k in ('xy', 'progress', 'min_range'):
    assert np.isfinite(np.asarray(out.info[k])).all(), k


def test_a_turtlebot_fault_keeps_the_episode_counters(tiny):
  """The env zeroes its own outputs on a fault, not the training wrapper's episode
  counters: the faulted episode is logged with the return and length it had."""
  from mjxnav.envs.wrappers import EpisodeWrapper
  env = EpisodeWrapper(tiny[0], 50, action_repeat=1)
  reset, step = jax.jit(env.reset), jax.jit(env.step)
  s = reset(jax.random.PRNGKey(0))
  s = step(step(s, jnp.int32(0)), jnp.int32(0))   # two forward steps: +5 each
  bad = s.replace(pipeline_state=s.pipeline_state.replace(
      qvel=s.pipeline_state.qvel.at[0].set(jnp.nan)))
  out = step(bad, jnp.int32(0))
  assert float(out.info['fault']) == 1 and float(out.reward) == 0
  assert float(out.info['steps']) == 3
  assert float(out.info['episode_metrics']['sum_reward']) == 10.0
  assert float(out.info['episode_metrics']['length']) == 3


CFG = dict(num_envs=8, iterations_per_chunk=25, replay_size=480, burn_in=40,
           batch_size=16, updates_per_iteration=2, mlp_features=(16,), hidden=16,
           episode_length=10, epsilon_start=1.0, epsilon_end=1.0, learning_rate=1e-3,
           target_update_period=20, eval_episodes=16)


@pytest.fixture(scope='session')
def fault_training():
  """Two chunks of DQN on the unstable spring (random actions: many pushes), run twice
  from the same key."""
  env = mjxnav.make('probe-spring', **UNSTABLE)
  trainer = dqn.make_train(env, dqn.DQNConfig(**CFG))
  runs = []
  for _ in range(2):
    ts = trainer.init(jax.random.PRNGKey(7))
    ms = []
    for _ in range(2):
      ts, m = trainer.run_chunk(ts)
      ms.append(jax.device_get(m))
    runs.append((ts, ms))
  return trainer, runs


def test_faults_are_counted_and_never_reach_replay_values_or_gradients(fault_training):
  trainer, [(ts, ms), _] = fault_training
  exp = jax.device_get(ts.buffer_state.experience)
  # The buffer holds all 50 iterations of every env (replay 60 per env).
  n = 50
  action, fault, skip = (np.asarray(exp[k])[:, :n] for k in ('action', 'fault', 'skip'))
  # By hand: from rest only a push moves the spring, and every push blows it up, so
  # a step faults exactly when it pushes, except on reset steps (which do not step).
  expected = (action == 1) & (skip == 0)
  np.testing.assert_array_equal(fault > 0, expected)
  assert expected.sum() > 50  # plenty of faults were injected
  assert sum(float(m['faults']) for m in ms) == expected.sum()
  # Every fault ended its episode and the env reset on the next step.
  nxt_skip = skip[:, 1:][fault[:, :-1] > 0]
  assert nxt_skip.size and np.all(nxt_skip == 1)
  # No NaN/inf reached the buffer; faulted frames were zeroed.
  for k, v in exp.items():
    assert np.isfinite(np.asarray(v, np.float64)).all(), k
  assert np.all(np.asarray(exp['obs'])[:, :n][fault > 0] == 0)
  # Sampled transitions whose window holds a fault carry zero weight.
  seq = trainer.buffer.sample(ts.buffer_state, jax.random.PRNGKey(0)).experience
  batch = dqn.make_transitions(seq, 1)
  has_fault = np.asarray(seq['fault'][:, 0]) > 0
  assert has_fault.any() and np.all(np.asarray(batch.valid)[has_fault] == 0)
  # Learning happened, with finite losses, gradients and params.
  assert float(ms[-1]['learning_frac']) == 1.0
  for m in ms:
    for k in ('loss', 'grad_norm', 'q_mean', 'td_abs', 'q_acting'):
      assert np.isfinite(m[k]), k
  for leaf in jax.tree.leaves((ts.params, ts.target_params, ts.opt_state)):
    assert np.isfinite(np.asarray(leaf)).all()


def test_fault_training_is_deterministic(fault_training):
  _, [(a, ma), (b, mb)] = fault_training
  for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  for x, y in zip(ma, mb):
    assert jax.tree.map(np.asarray, x).keys() == y.keys()
    for k in x:
      np.testing.assert_array_equal(x[k], y[k])


def test_greedy_evaluation_counts_faults(fault_training):
  trainer, [(ts, _), _] = fault_training
  ev = jax.device_get(trainer.evaluate(ts.params, jax.random.PRNGKey(3), 16))
  # Every episode starts at rest, so the greedy action there decides everything:
  # a push faults at once (length 1), holding never faults (the time limit, 10).
  q0 = trainer.policy_q(ts.params, jnp.zeros((1, 2)))[0]
  pushes = int(jnp.argmax(q0)) == 1
  assert float(ev['fault_rate']) == float(pushes)
  assert float(ev['length_mean']) == (1.0 if pushes else 10.0)
  assert np.isfinite(float(ev['return_mean']))
