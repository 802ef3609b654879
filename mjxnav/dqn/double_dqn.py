"""The paper's learner: double dueling DQN with an on-device replay buffer.

One iteration: epsilon-greedy acting of every env -> env step -> replay add -> K
gradient updates of B sampled n-step transitions (after burn-in) -> hard target sync
when due (counted in gradient updates).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjxnav.distributed import AXIS
from mjxnav.dqn import trainer
from mjxnav.dqn.network import linear_epsilon
from mjxnav.dqn.replay import make_buffer, make_item
from mjxnav.dqn.targets import dqn_loss, hflip_augment, make_transitions
from mjxnav.dqn.trainer import Setup, TrainState

# The learner's part of the state. Updates carry only this (never the buffer), so
# neither the K-update scan nor the burn-in `cond` (a `select` under vmapped seeds)
# ever copies the replay buffer.
_LEARNER = ('params', 'target_params', 'opt_state', 'updates', 'last_sync')


def make(s: Setup) -> trainer.Trainer:
  """The DQN `Trainer` of a checked `Setup` (see `mjxnav.dqn.make_train`)."""
  cfg = s.config
  E, K, n = cfg.num_envs, cfg.updates_per_iteration, cfg.n_step
  replay_size = cfg.resolved_replay_size()
  # The per-device buffer: rows of E/n envs, the same replay_size // E steps each, so
  # the global buffer is the single-device layout split on the env axis.
  buffer = make_buffer(s.envs_per_device, cfg.batch_size // s.num_devices, n, replay_size // E)
  start_iterations = max(-(-cfg.burn_in // E), n + 1)
  apply = s.network.apply
  smdp = cfg.discount_mode == 'smdp'

  def init_one(key, shard):
    k_net, k_env, k_loop = jax.random.split(key, 3)
    params = s.init_params(k_net)
    env_state = s.reset_envs(k_env, shard)
    item = make_item(env_state.obs[0], jnp.zeros((), jnp.int32),
                     jax.tree.map(lambda x: x[0], env_state), cfg.discount, smdp)
    zero = jnp.zeros((), jnp.int32)
    return TrainState(params=params, target_params=params,
                      opt_state=s.optimizer.init(params), buffer_state=buffer.init(item),
                      env_state=env_state, key=k_loop, iteration=zero, updates=zero,
                      last_sync=zero, fill=zero, episodes=zero)

  def update(buffer_state, learner, key):
    # Each device samples B/n from its own rows; one device keeps the unsplit key.
    if s.num_devices > 1:
      key = jax.random.fold_in(key, jax.lax.axis_index(AXIS))
    if cfg.augment_hflip:  # (an extra split only when on: unchanged runs stay bit-identical)
      key, k_flip = jax.random.split(key)
    batch = make_transitions(buffer.sample(buffer_state, key).experience, n)
    if cfg.augment_hflip:
      batch = hflip_augment(batch, k_flip, cfg.augment_hflip)
    batch = batch._replace(ret=batch.ret * cfg.reward_scale)
    params, opt_state, m = trainer.gradient_step(
        s, learner['params'], learner['opt_state'], dqn_loss, learner['target_params'], batch,
        apply, cfg.huber_delta, AXIS)
    updates = learner['updates'] + 1
    # Hard sync, counted in gradient updates (see the package docstring).
    sync = (updates - learner['last_sync']) >= cfg.target_update_period
    target_params = jax.tree.map(lambda p, t: jnp.where(sync, p, t), params,
                                 learner['target_params'])
    learner = {'params': params, 'target_params': target_params, 'opt_state': opt_state,
               'updates': updates, 'last_sync': jnp.where(sync, updates, learner['last_sync'])}
    return learner, trainer.in_reward_units(cfg, m)

  def learn(learner, buffer_state, key):
    learner, m = jax.lax.scan(lambda l, k: update(buffer_state, l, k), learner,
                              jax.random.split(key, K))
    return learner, jax.tree.map(jnp.mean, m)

  def no_learn(learner, buffer_state, key):
    return learner, {k: jnp.zeros((), jnp.float32) for k in trainer.LEARN_METRICS}

  def act(ts: TrainState):
    """One step of every env, epsilon-greedy, its items added to the buffer."""
    shard = jax.lax.axis_index(AXIS)
    key, k_explore, k_rand, k_learn = jax.random.split(ts.key, 4)
    obs = ts.env_state.obs
    q = apply(ts.params, obs)
    eps = linear_epsilon(cfg, ts.iteration.astype(jnp.float32) * E)
    action = trainer.explore(s, q, eps, k_explore, k_rand, shard)
    nxt = jax.vmap(s.train_env.step)(ts.env_state, action)
    item = make_item(obs, action, nxt, cfg.discount, smdp)
    buffer_state = buffer.add(ts.buffer_state, jax.tree.map(lambda x: x[:, None], item))
    ts = ts.replace(env_state=nxt, buffer_state=buffer_state, key=key,
                    iteration=ts.iteration + 1, fill=ts.fill + 1)
    stats = trainer.episode_stats(nxt, item)
    stats.update(epsilon=eps, q_acting=trainer.acting_q_mean(q) / cfg.reward_scale)
    ts = ts.replace(episodes=ts.episodes + stats['episodes'].astype(jnp.int32))
    return ts, (k_learn, stats)

  def learn_phase(ts: TrainState, k_learn):
    """K gradient updates on samples of the buffer (after burn-in)."""
    learning = ts.fill >= start_iterations
    learner = {f: getattr(ts, f) for f in _LEARNER}
    learner, lm = jax.lax.cond(learning, learn, no_learn, learner, ts.buffer_state, k_learn)
    return ts.replace(**learner), lm, learning

  def iteration(ts: TrainState, _):
    ts, (k_learn, stats) = act(ts)
    ts, lm, learning = learn_phase(ts, k_learn)
    return ts, {**lm, **stats, 'learning': learning.astype(jnp.float32)}

  def learn_part(ts: TrainState, k_learn):
    learner, _ = learn({f: getattr(ts, f) for f in _LEARNER}, ts.buffer_state, k_learn)
    return ts.replace(**learner)

  def act_part(ts: TrainState):
    ts, (k_learn, _) = act(ts)
    return ts, k_learn

  # The two halves of an iteration, for profiles (`app.bench`): acting and storing, and
  # K updates (whatever the burn-in).
  parts = {'act': act_part, 'learn': learn_part}
  return trainer.build(s, init_one, iteration, buffer=buffer, replay_size=replay_size,
                       start_iterations=start_iterations, parts=parts)
