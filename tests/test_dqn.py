"""Double dueling DQN: targets by hand, replay masking, probe envs with known Q*."""


import flashbax as fbx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import mjxnav
from mjxnav import config as config_lib
from mjxnav import dqn
from mjxnav.errors import ConfigError

# A tiny learner for the vector probes: converges in ~1,000 updates.
PROBE = dict(total_steps=10**6, num_envs=32, iterations_per_chunk=100, replay_size=3200,
             burn_in=320, batch_size=64, updates_per_iteration=1,
             target_update_period=50, learning_rate=3e-3, epsilon_decay_steps=1600,
             epsilon_end=0.1, mlp_features=(32,), hidden=32, episode_length=8)

PIXEL = dict(total_steps=10**6, num_envs=32, iterations_per_chunk=100, replay_size=20_000,
             burn_in=1000, batch_size=64, updates_per_iteration=1,
             target_update_period=200, learning_rate=1e-3, epsilon_decay_steps=10_000,
             conv_features=(8, 16, 16), conv_kernels=(4, 3, 3), conv_strides=(2, 2, 1),
             hidden=64, discount=0.9, episode_length=20)


def _allclose(a, b, **kw):
  np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6, **kw)


# ------------------------------------------------------------------ targets by hand

def test_double_q_selects_with_online_and_evaluates_with_target():
  q_online = jnp.array([[1.0, 3.0, 2.0], [5.0, 0.0, 0.0]])
  q_target = jnp.array([[10.0, 20.0, 30.0], [7.0, 8.0, 9.0]])
  _allclose(dqn.double_q_select(q_online, q_target), [20.0, 7.0])  # not max: [30, 9]


def test_loss_td_target_and_gradient_by_hand():
  # Tabular "network": obs are state indices, params are Q tables (S=2, A=2).
  apply = lambda p, obs: p['q'][obs]
  online = {'q': jnp.array([[0.0, 1.0], [2.0, 0.0]])}
  target = {'q': jnp.array([[5.0, 6.0], [7.0, 8.0]])}
  batch = dqn.Transitions(obs=jnp.array([0, 1]), action=jnp.array([1, 0]),
                          ret=jnp.array([1.0, -1.0]), boot_discount=jnp.array([0.5, 0.0]),
                          next_obs=jnp.array([1, 0]), valid=jnp.array([1.0, 1.0]))
  # Sample 0: y = 1 + 0.5 * Q_target(1, argmax Q_online(1)=0) = 4.5, q = 1, td = 3.5,
  # Huber(3.5) = 3.0. Sample 1 (terminal): y = -1, q = 2, td = -3, Huber = 2.5.
  (loss, aux), grads = jax.value_and_grad(dqn.dqn_loss, has_aux=True)(
      online, target, batch, apply, 1.0)
  _allclose(loss, (3.0 + 2.5) / 2)
  _allclose(aux['td_abs'], (3.5 + 3.0) / 2)
  # Huber slope is clipped at 1; the mean over 2 samples halves it; no gradient
  # flows through the bootstrap (online[1, 0] gets only sample 1's +0.5).
  _allclose(grads['q'], [[0.0, -0.5], [0.5, 0.0]])


def test_nstep_window_by_hand():
  f = lambda *rows: jnp.array(rows, jnp.float32)
  r = f([1, 2, 3], [1, 2, 3], [1, 2, 3], [1, 2, 3], [1, 2, jnp.nan], [1, 2, 3])
  d = f([.5, .5, .5], [.5, .5, .5], [.5, .5, .5], [.25, .5, .9], [.5, .5, .5], [.5, .5, .5])
  done = f([0, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 1, 0])
  term = f([0, 0, 0], [0, 1, 0], [0, 0, 0], [0, 0, 0], [0, 1, 0], [0, 1, 0])
  fault = f([0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 1], [0, 1, 0])
  w = dqn.nstep_window(r, d, done, term, fault)
  # open window; termination at item 1; truncation at item 0 (bootstraps);
  # SMDP discounts; NaN after the window closed; fault inside the window.
  _allclose(w.ret, [1 + .5 * 2 + .25 * 3, 1 + .5 * 2, 1, 1 + .25 * 2 + .125 * 3, 2, 2])
  _allclose(w.boot_discount, [.125, 0, .5, .25 * .5 * .9, 0, 0])
  np.testing.assert_array_equal(w.boot_index, [3, 2, 1, 3, 2, 2])
  np.testing.assert_array_equal(w.fault, [False, False, False, False, False, True])


def test_make_transitions_masks_reset_pairs_and_faults():
  # B=4 sequences of n+1=3 items; obs are the item's time index.
  seq = {
      'obs': jnp.array([[0., 1., 2.], [5., 6., 7.], [3., 4., 5.], [8., 9., 10.]])[..., None],
      'action': jnp.ones((4, 3), jnp.int32),
      'reward': jnp.array([[1., 1., 1.], [1., 1., 1.], [1., 1e6, 1.], [1., 1., 1.]]),
      'discount': jnp.full((4, 3), 0.5),
      'done': jnp.array([[0., 1., 0.], [1., 0., 0.], [0., 1., 0.], [0., 0., 0.]]),
      'terminal': jnp.array([[0., 1., 0.], [0., 0., 0.], [0., 1., 0.], [0., 0., 0.]]),
      'skip': jnp.array([[0., 0., 1.], [1., 0., 0.], [0., 0., 1.], [0., 0., 0.]]),
      'fault': jnp.array([[0., 0., 0.], [0., 0., 0.], [0., 1., 0.], [0., 0., 0.]]),
  }
  t = dqn.make_transitions(seq, n_step=2)
  np.testing.assert_array_equal(t.valid, [1, 0, 0, 1])  # reset pair; fault in window
  _allclose(t.ret, [1.5, 0, 0, 1.5])
  _allclose(t.boot_discount, [0, 0, 0, 0.25])
  _allclose(t.next_obs[:, 0], [2, 0, 0, 10])  # terminal obs; masked -> 0; o_{t+2}


def test_dueling_head_identity():
  net = dqn.QNetwork(num_actions=4, obs_ndim=3, conv_features=(4, 4, 4),
                     conv_kernels=(3, 3, 3), conv_strides=(2, 2, 1), hidden=8)
  obs = jax.random.randint(jax.random.PRNGKey(1), (5, 12, 16, 3), 0, 256).astype(jnp.uint8)
  params = net.init(jax.random.PRNGKey(0), obs)
  q, v, a = net.apply(params, obs, return_parts=True)
  assert q.shape == (5, 4) and v.shape == (5, 1) and q.dtype == jnp.float32
  _allclose(q, v + a - a.mean(-1, keepdims=True))
  _allclose((q - v).mean(-1), np.zeros(5))
  # Unbatched obs and a vector torso work too.
  assert net.apply(params, obs[0]).shape == (4,)
  mlp = dqn.QNetwork(num_actions=3, obs_ndim=1, mlp_features=(8,), hidden=8)
  p2 = mlp.init(jax.random.PRNGKey(0), jnp.zeros((2, 7)))
  assert mlp.apply(p2, jnp.zeros((2, 6, 7))).shape == (2, 6, 3)


def test_uint8_pixels_are_scaled_inside_the_network():
  net = dqn.QNetwork(num_actions=2, obs_ndim=3, conv_features=(2, 2, 2),
                     conv_kernels=(3, 3, 3), conv_strides=(1, 1, 1), hidden=4)
  img = jax.random.randint(jax.random.PRNGKey(3), (2, 6, 8, 3), 0, 256).astype(jnp.uint8)
  params = net.init(jax.random.PRNGKey(0), img)
  _allclose(net.apply(params, img), net.apply(params, img.astype(jnp.float32) / 255.0))


def test_bfloat16_compute_matches_float32_with_float32_params():
  kw = dict(num_actions=3, obs_ndim=3, conv_features=(8, 8, 8), conv_kernels=(3, 3, 3),
            conv_strides=(2, 2, 1), hidden=16)
  net32, net16 = dqn.QNetwork(**kw), dqn.QNetwork(**kw, compute_dtype='bfloat16')
  img = jax.random.randint(jax.random.PRNGKey(4), (6, 12, 16, 3), 0, 256).astype(jnp.uint8)
  params = net32.init(jax.random.PRNGKey(0), img)
  # Same parameter tree, kept in float32 (Adam state and checkpoints are unchanged).
  p16 = net16.init(jax.random.PRNGKey(0), img)
  assert jax.tree.structure(p16) == jax.tree.structure(params)
  assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(p16))
  q32, q16 = net32.apply(params, img), net16.apply(params, img)
  assert q16.dtype == jnp.float32
  # bf16 has an 8-bit mantissa: ~0.4% relative per rounding, a few % after 4 layers.
  scale = float(jnp.abs(q32).max())
  assert 0 < float(jnp.abs(q16 - q32).max()) < 0.05 * scale
  with pytest.raises(ConfigError, match='compute_dtype'):
    dqn.DQNConfig(compute_dtype='float16')


def test_huber_and_gradient_clipping():
  x = jnp.array([-3.0, -0.5, 0.0, 0.5, 3.0])
  _allclose(optax.huber_loss(x, delta=1.0), [2.5, 0.125, 0.0, 0.125, 2.5])
  slope = jax.vmap(jax.grad(lambda t: optax.huber_loss(t, delta=1.0)))(x)
  _allclose(slope, [-1, -0.5, 0, 0.5, 1])
  # The optimizer clips the global norm at 1 before Adam: its updates equal Adam on
  # clipped gradients and differ from Adam on raw ones (Adam is not scale-invariant
  # across steps of different norms).
  cfg = dqn.DQNConfig(max_grad_norm=1.0, learning_rate=0.1)
  params = {'w': jnp.zeros(3)}
  grads = [{'w': jnp.array([0.3, 0.0, 0.4])}, {'w': jnp.array([30.0, -40.0, 0.0])}]

  def run(opt, gs):
    state, out = opt.init(params), []
    for g in gs:
      u, state = opt.update(g, state, params)
      out.append(u['w'])
    return np.stack(out)

  clip = lambda g: jax.tree.map(lambda v: v / max(1.0, float(dqn.network.tree_norm(g))), g)
  ours = run(dqn.make_optimizer(cfg), grads)
  np.testing.assert_allclose(ours, run(optax.adam(0.1), [clip(g) for g in grads]), rtol=1e-5)
  assert not np.allclose(ours, run(optax.adam(0.1), grads))


def test_linear_learning_rate_decay_reaches_zero_at_the_runs_last_update():
  # PQN: 4 iterations of 8 envs x 2 steps, 1 epoch x 2 minibatches: 8 updates. Adam's
  # update for a constant gradient is the rate itself (m_hat / sqrt(v_hat) = 1).
  cfg = dqn.DQNConfig(algorithm='pqn', num_envs=8, rollout_steps=2, epochs=1, minibatches=2,
                      total_steps=64, learning_rate=0.1, adam_eps=1e-12, lr_decay='linear')
  assert cfg.total_updates == 8
  opt, params = dqn.make_optimizer(cfg), {'w': jnp.zeros(())}
  state, steps = opt.init(params), []
  for _ in range(9):
    u, state = opt.update({'w': jnp.float32(0.5)}, state, params)
    steps.append(-float(u['w']))
  np.testing.assert_allclose(steps, [0.1 * (1 - k / 8) for k in range(8)] + [0.0], atol=1e-6)
  # DQN counts K updates per env step of every env once the replay holds burn_in.
  d = dqn.DQNConfig(total_steps=10_000, burn_in=2_000, num_envs=100, updates_per_iteration=4)
  assert d.total_updates == 80 * 4


def test_linear_epsilon_schedule():
  cfg = dqn.DQNConfig(epsilon_start=1.0, epsilon_end=0.1, epsilon_decay_steps=1000)
  _allclose([dqn.linear_epsilon(cfg, jnp.float32(s)) for s in (0, 500, 1000, 5000)],
            [1.0, 0.55, 0.1, 0.1])


# ---------------------------------------------------------------------- config

@pytest.mark.parametrize('bad', [
    dict(total_steps=-1), dict(total_steps=0), dict(num_envs=0), dict(batch_size=0),
    dict(replay_size=16, batch_size=32), dict(replay_size=1000, burn_in=2000),
    dict(replay_size=64, num_envs=64), dict(n_step=0), dict(learning_rate=0.0),
    dict(discount=1.5), dict(discount_mode='bogus'), dict(epsilon_end=2.0),
    dict(target_update_period=0), dict(updates_per_iteration=0),
    dict(conv_features=(8, 8), conv_kernels=(3, 3, 3)), dict(num_seeds=0),
    dict(episode_length=0), dict(eval_episodes=-1), dict(max_grad_norm=-1.0),
    dict(iterations_per_chunk=0), dict(total_steps=1.5), dict(reward_scale=0.0),
    dict(augment_hflip=(0, 0, 1)), dict(augment_hflip=(1, 2)), dict(best_by='reward'),
])
def test_bad_config_raises(bad):
  with pytest.raises(ConfigError):
    dqn.DQNConfig(**bad)


def test_overrides_and_env_checks():
  cfg = config_lib.apply_overrides(dqn.DQNConfig(), ['total_steps=5e6', 'n_step=3',
                                                     'conv_features=16,32,32'])
  assert cfg.total_steps == 5_000_000 and cfg.n_step == 3
  assert cfg.conv_features == (16, 32, 32)
  with pytest.raises(ConfigError):
    config_lib.apply_overrides(cfg, ['num_envs=-4'])
  with pytest.raises(ConfigError, match='smdp'):
    dqn.make_train(mjxnav.make('probe-constant'), dqn.DQNConfig(discount_mode='smdp',
                                                                **PROBE))
  with pytest.raises(ConfigError, match='unwrapped'):
    from mjxnav.envs.wrappers import wrap_for_training
    dqn.make_train(wrap_for_training(mjxnav.make('probe-constant'), 4),
                   dqn.DQNConfig(**PROBE))


def test_eval_env_is_what_the_evaluations_play():
  """`eval_env` replaces the training env in `Trainer.evaluate` only: probe-constant
  pays 1 in its one step, probe-continuing 1 per step until the 8-step limit."""
  train_env, eval_env = mjxnav.make('probe-constant'), mjxnav.make('probe-continuing')
  cfg = dqn.DQNConfig(**PROBE)
  for env, expected in ((None, 1.0), (eval_env, 8.0)):
    trainer = dqn.make_train(train_env, cfg, eval_env=env)
    ts = trainer.init(jax.random.PRNGKey(0))
    ev = jax.device_get(trainer.evaluate(ts.params, jax.random.PRNGKey(1), 4))
    assert float(ev['return_mean']) == expected
  with pytest.raises(ConfigError, match='eval_env must match the training env: 1 actions'):
    dqn.make_train(train_env, cfg, eval_env=mjxnav.make('probe-action-reward'))


# ----------------------------------------------------------------- probe learning

def _train(env, chunks, **overrides):
  cfg = dqn.DQNConfig(**{**PROBE, **overrides})
  trainer = dqn.make_train(env, cfg)
  ts = trainer.init(jax.random.PRNGKey(0))
  metrics = []
  for _ in range(chunks):
    ts, m = trainer.run_chunk(ts)
    metrics.append(jax.device_get(m))
  return trainer, ts, metrics


@pytest.mark.parametrize('name,env_kw,cfg_kw,obs,q_star', [
    ('probe-constant', {}, {}, [[0.]], [[1.]]),
    ('probe-obs-reward', {}, {}, [[1.], [-1.]], [[1.], [-1.]]),
    ('probe-discount', {}, dict(discount=0.5), [[0.], [1.]], [[0.5], [1.]]),
    # Q-learning is off-policy: exploring half the time, Q* of the bad action is learned.
    ('probe-action-reward', {}, dict(epsilon_end=0.5), [[0.]], [[-1., 1.]]),
    ('probe-obs-action', {}, dict(epsilon_end=0.5), [[1.], [-1.]], [[-1., 1.], [1., -1.]]),
    ('probe-fault', {}, {}, [[0.]], [[1.]]),
    # Time limits bootstrap: 1 / (1 - 0.5). (Treated as terminal it would be 5/3 here.)
    ('probe-continuing', {}, dict(discount=0.5, episode_length=5, learning_rate=1e-2),
     [[0.]], [[2.]]),
    # SMDP discount: the first step "lasts" 3 low-level steps, so Q*(0) = 0.5**3.
    ('probe-discount', dict(duration=(3, 1)), dict(discount=0.5, discount_mode='smdp'),
     [[0.], [1.]], [[0.125], [1.]]),
    # n-step returns (n=3 spans the whole 2-step episode): the same Q* as 1-step.
    ('probe-discount', {}, dict(discount=0.5, n_step=3), [[0.], [1.]], [[0.5], [1.]]),
    # reward_scale: Q* in scaled units (2x here).
    ('probe-discount', {}, dict(discount=0.5, reward_scale=2.0), [[0.], [1.]], [[1.], [2.]]),
])
def test_probe_learns_optimal_q(name, env_kw, cfg_kw, obs, q_star):
  env = mjxnav.make(name, **env_kw)
  trainer, ts, metrics = _train(env, 10, **cfg_kw)
  q = trainer.policy_q(ts.params, jnp.array(obs, jnp.float32))
  np.testing.assert_allclose(np.asarray(q), q_star, atol=0.05)
  assert np.isfinite(metrics[-1]['loss'])
  if name == 'probe-fault':
    assert sum(m['faults'] for m in metrics) > 0
    # Every fault transition sits in replay and is sampled; none is valid.
    big = jax.vmap(lambda k: trainer.buffer.sample(ts.buffer_state, k).experience)(
        jax.random.split(jax.random.PRNGKey(6), 20))
    seq = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), big)
    t = dqn.make_transitions(seq, 1)
    first_bad = (seq['fault'][:, 0] > 0) | (seq['skip'][:, 0] > 0)
    assert first_bad.sum() > 100 and (~first_bad).sum() > 100
    assert np.all(np.asarray(t.valid)[np.asarray(first_bad)] == 0)
    assert np.all(np.asarray(t.valid)[~np.asarray(first_bad)] == 1)
    assert np.isfinite(np.asarray(t.obs)).all() and np.isfinite(np.asarray(t.next_obs)).all()
    # Gradients with the faulty samples present equal those with them removed.
    apply = trainer.network.apply
    grad = jax.jit(jax.grad(lambda p, b: dqn.dqn_loss(p, ts.target_params, b, apply, 1.0)[0]))
    g = grad(ts.params, t)
    keep = np.asarray(t.valid) > 0
    g2 = grad(ts.params, jax.tree.map(lambda x: x[keep], t))
    for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(g2)):
      assert np.isfinite(np.asarray(a)).all()
      np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-7)


def test_flashbax_buffer_never_samples_across_the_write_head():
  # A full ring buffer: sequences are contiguous in time, so (newest, oldest) is never
  # a pair. Items carry their add time t; a sampled pair must be (t, t + 1).
  buf = fbx.make_trajectory_buffer(add_batch_size=2, sample_batch_size=512,
                                   sample_sequence_length=2, period=1,
                                   min_length_time_axis=2, max_length_time_axis=5)
  state = buf.init({'t': jnp.zeros((), jnp.int32)})
  for t in range(13):
    state = buf.add(state, {'t': jnp.full((2, 1), t, jnp.int32)})
  s = buf.sample(state, jax.random.PRNGKey(0)).experience['t']
  np.testing.assert_array_equal(s[:, 1], s[:, 0] + 1)
  assert s.min() >= 8


# ------------------------------------------------------------------- pixel probe

@pytest.fixture(scope='session')
def pixel():
  env = mjxnav.make('probe-pixel-corridor')
  trainer = dqn.make_train(env, dqn.DQNConfig(**PIXEL))
  ts0 = trainer.init(jax.random.PRNGKey(0))
  untrained = jax.device_get(trainer.evaluate(ts0.params, jax.random.PRNGKey(7), 256))
  ts = ts0
  for _ in range(8):
    ts, m = trainer.run_chunk(ts)
  jax.block_until_ready(m)
  return trainer, ts, untrained, jax.device_get(m)


def test_pixel_probe_learns_to_see(pixel):
  trainer, ts, untrained, last = pixel
  ev = jax.device_get(trainer.evaluate(ts.params, jax.random.PRNGKey(7), 256))
  assert untrained['success_rate'] < 0.2
  assert ev['success_rate'] >= 0.9, ev
  assert ev['return_mean'] >= 9.0
  assert last['updates'] > 0 and last['learning_frac'] == 1.0


def test_no_recompilation_after_first_chunk(pixel):
  trainer, ts, _, _ = pixel
  # The fixture ran 8 chunks; one more (on a copy: run_chunk donates its input).
  trainer.run_chunk(jax.tree.map(jnp.copy, ts))
  assert trainer.run_chunk._cache_size() == 1


def test_evaluation_reproducible_from_its_seed(pixel):
  trainer, ts, _, _ = pixel
  a = jax.device_get(trainer.evaluate(ts.params, jax.random.PRNGKey(11), 256))
  b = jax.device_get(trainer.evaluate(ts.params, jax.random.PRNGKey(11), 256))
  assert a == b
  assert trainer.evaluate._cache_size() == 1


def test_hflip_augment_by_hand():
  b, h, w = 64, 2, 3
  obs = jnp.arange(b * h * w * 3, dtype=jnp.int32).reshape(b, h, w, 3).astype(jnp.uint8)
  t = dqn.Transitions(obs=obs, action=jnp.arange(b, dtype=jnp.int32) % 3,
                      ret=jnp.zeros(b), boot_discount=jnp.ones(b), next_obs=obs + 1,
                      valid=jnp.ones(b))
  out = dqn.hflip_augment(t, jax.random.PRNGKey(3), (2, 1, 0))
  o, a = np.asarray(obs), np.asarray(t.action)
  flipped = np.array([not np.array_equal(np.asarray(out.obs[i]), o[i]) for i in range(b)])
  assert 16 < flipped.sum() < 48                    # each sample a fair coin
  for i in range(b):
    want = o[i, :, ::-1] if flipped[i] else o[i]    # column j <- column w-1-j
    np.testing.assert_array_equal(np.asarray(out.obs[i]), want)
    np.testing.assert_array_equal(np.asarray(out.next_obs[i]), want + 1)
    assert int(out.action[i]) == ((2 - a[i]) if flipped[i] else a[i])
  with pytest.raises(ConfigError, match='augment_hflip'):   # vector obs cannot mirror
    dqn.make_train(mjxnav.make('probe-constant'), dqn.DQNConfig(**PROBE, augment_hflip=(0,)))
  with pytest.raises(ConfigError, match='3 entries'):
    dqn.make_train(mjxnav.make('probe-pixel-corridor'),
                   dqn.DQNConfig(**PIXEL, augment_hflip=(1, 0)))


def test_pixel_probe_learns_with_mirrored_replay():
  # The corridor is left-right symmetric with left and right swapped, so replay
  # mirrored with that map is as true as the original: learning still succeeds. (The
  # transform itself is checked by hand above. Left unmapped, the mirrored samples
  # teach the wrong turn: 33% success with this key, but 93% with key 1, too
  # seed-dependent to assert.)
  env = mjxnav.make('probe-pixel-corridor')
  trainer = dqn.make_train(env, dqn.DQNConfig(**PIXEL, augment_hflip=(2, 1, 0)))
  ts = trainer.init(jax.random.PRNGKey(0))
  for _ in range(8):
    ts, _ = trainer.run_chunk(ts)
  ev = jax.device_get(trainer.evaluate(ts.params, jax.random.PRNGKey(7), 256))
  assert ev['success_rate'] >= 0.9, ev


def test_several_seeds_vmapped():
  env = mjxnav.make('probe-action-reward')
  trainer, ts, metrics = _train(env, 2, num_seeds=2)
  kernel = ts.params['params']['Dense_0']['kernel']
  assert kernel.shape[0] == 2
  assert not np.allclose(np.asarray(kernel[0]), np.asarray(kernel[1]))
  assert metrics[-1]['loss'].shape == (2,)
  ev = trainer.evaluate(ts.params, jax.random.PRNGKey(0), 8)
  assert ev['success_rate'].shape == (2,)
  assert trainer.env_steps(ts) == 2 * PROBE['num_envs'] * PROBE['iterations_per_chunk']


# ------------------------------------------------------------------------- PQN

def test_lambda_returns_by_hand():
  """G_t = r_t + d_t (1 - term_t) [(1 - l) q_t + l G_{t+1}], cut (l = 0) where asked
  and at the rollout's end; one env, gamma 0.5, lambda 0.5."""
  r = jnp.array([1.0, 2.0, 3.0, 4.0])
  d = jnp.full(4, 0.5)
  term = jnp.array([0.0, 0.0, 1.0, 0.0])
  cut = jnp.array([0.0, 0.0, 1.0, 1.0])
  q_next = jnp.array([10.0, 20.0, 30.0, 40.0])
  g3 = 4 + 0.5 * 40                       # the rollout's last: bootstrap alone
  g2 = 3.0                                # terminal: no bootstrap
  g1 = 2 + 0.5 * (0.5 * 20 + 0.5 * g2)
  g0 = 1 + 0.5 * (0.5 * 10 + 0.5 * g1)
  _allclose(dqn.lambda_returns(r, d, term, cut, q_next, 0.5), [g0, g1, g2, g3])
  # lambda = 0: one-step targets; lambda = 1: Monte Carlo up to a cut.
  _allclose(dqn.lambda_returns(r, d, term, cut, q_next, 0.0), r + d * (1 - term) * q_next)
  mc1 = 2 + 0.5 * g2
  _allclose(dqn.lambda_returns(r, d, term, cut, q_next, 1.0)[:2], [1 + 0.5 * mc1, mc1])


def test_rollout_targets_cut_at_episode_ends_and_mask_resets_and_faults():
  """Items of one env (time-major): an episode truncated at t = 1 (bootstrap from the
  frame it ended on), the reset step t = 2 (masked), a fault at t = 3 (masked, and
  t = 2's chain does not reach it), t = 4 the rollout's last."""
  T = 5
  col = lambda *v: jnp.array(v, jnp.float32)[:, None]
  items = {'reward': col(1, 1, 0, 0, 1), 'discount': jnp.full((T, 1), 0.9),
           'done': col(0, 1, 0, 1, 0), 'terminal': col(0, 0, 0, 1, 0),
           'skip': col(0, 0, 1, 0, 0), 'fault': col(0, 0, 0, 1, 0)}
  q_t = jnp.stack([jnp.full((1, 2), v) for v in (5.0, 6.0, 7.0, 8.0, 9.0)])  # (T, 1, 2)
  q_last = jnp.full((1, 2), 10.0)
  g, valid = dqn.rollout_targets(items, q_t, q_last, 0.5, reward_scale=2.0)
  _allclose(valid[:, 0], [1, 1, 0, 0, 1])
  g1 = 2 + 0.9 * 7.0                      # truncated: max Q of the frame after, alone
  g0 = 2 + 0.9 * (0.5 * 6.0 + 0.5 * g1)
  g4 = 2 + 0.9 * 10.0
  _allclose(g[:, 0], [g0, g1, 0, 0, g4])


PQN = dict(algorithm='pqn', total_steps=10**6, num_envs=32, rollout_steps=4, epochs=2,
           minibatches=4, iterations_per_chunk=25, learning_rate=3e-3,
           epsilon_decay_steps=1600, epsilon_end=0.1, mlp_features=(32,), hidden=32,
           episode_length=8, max_grad_norm=10.0)


@pytest.mark.parametrize('name,env_kw,cfg_kw,obs,q_star', [
    ('probe-obs-action', {}, dict(epsilon_end=0.5), [[1.], [-1.]], [[-1., 1.], [1., -1.]]),
    ('probe-discount', {}, dict(discount=0.5), [[0.], [1.]], [[0.5], [1.]]),
    # SMDP: the first step lasts 3 low-level steps.
    ('probe-discount', dict(duration=(3, 1)), dict(discount=0.5, discount_mode='smdp'),
     [[0.], [1.]], [[0.125], [1.]]),
    # Time limits bootstrap (the lambda chain is cut at the truncation).
    ('probe-continuing', {}, dict(discount=0.5, episode_length=5, learning_rate=1e-2),
     [[0.]], [[2.]]),
    ('probe-fault', {}, {}, [[0.]], [[1.]]),
])
def test_pqn_learns_optimal_q(name, env_kw, cfg_kw, obs, q_star):
  env = mjxnav.make(name, **env_kw)
  trainer = dqn.make_train(env, dqn.DQNConfig(**{**PQN, **cfg_kw}))
  ts = trainer.init(jax.random.PRNGKey(0))
  for _ in range(6):
    ts, m = trainer.run_chunk(ts)
  q = trainer.policy_q(ts.params, jnp.array(obs, jnp.float32))
  np.testing.assert_allclose(np.asarray(q), q_star, atol=0.05)
  m = jax.device_get(m)
  assert np.isfinite(m['loss']) and m['learning_frac'] == 1.0
  assert trainer.buffer is None and ts.target_params is None  # no replay, no target net
  if name == 'probe-fault':
    assert m['faults'] > 0 and m['valid_frac'] < 1.0


def test_pqn_pixel_probe_learns_to_see():
  env = mjxnav.make('probe-pixel-corridor')
  cfg = dqn.DQNConfig(**{**PQN, **{k: PIXEL[k] for k in (
      'conv_features', 'conv_kernels', 'conv_strides', 'hidden', 'discount', 'episode_length')},
      'learning_rate': 1e-3, 'epsilon_decay_steps': 10_000, 'rollout_steps': 8})
  trainer = dqn.make_train(env, cfg)
  ts = trainer.init(jax.random.PRNGKey(0))
  for _ in range(8):
    ts, _ = trainer.run_chunk(ts)
  ev = jax.device_get(trainer.evaluate(ts.params, jax.random.PRNGKey(7), 256))
  assert ev['success_rate'] >= 0.9, ev
  assert 'LayerNorm_0' in ts.params['params']  # PQN's torso


def test_pqn_minibatches_must_split_the_envs():
  with pytest.raises(ConfigError, match='minibatches'):
    dqn.DQNConfig(algorithm='pqn', num_envs=10, rollout_steps=1, minibatches=4)
  with pytest.raises(ConfigError, match='minibatches'):
    dqn.make_train(mjxnav.make('probe-constant'),
                   dqn.DQNConfig(algorithm='pqn', num_envs=6, rollout_steps=2, minibatches=4))
