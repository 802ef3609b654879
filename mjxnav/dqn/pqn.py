"""Parallel Q-learning (PQN; Gallici et al. 2024, "Simplifying Deep Temporal
Difference Learning"): no replay buffer and no target network.

One iteration: a rollout of T = `rollout_steps` epsilon-greedy steps of every env
(its Q-values kept), Q(lambda) returns of the rollout in one reverse scan
(`targets.rollout_targets`; termination, truncation, reset steps and faults handled as
the DQN's n-step windows handle them), then `epochs` passes over the rollout, each of
`minibatches` gradient steps on a disjoint share of the envs (a fresh permutation of
the envs per pass). The network carries LayerNorm in its torso (`layer_norm`), which
keeps bootstrapping from the online network stable.

The Q-values computed while acting are the current network's (the parameters do not
change within a rollout), so the targets cost no extra forward pass but the one at the
rollout's last observation. Every frame is used right after it is made and then
dropped: no buffer to write to or sample from.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.sharding import PartitionSpec as P

from mjxnav.distributed import AXIS
from mjxnav.dqn import trainer
from mjxnav.dqn.network import linear_epsilon
from mjxnav.dqn.replay import make_item
from mjxnav.dqn.targets import hflip_augment_obs, q_loss, rollout_targets
from mjxnav.dqn.trainer import Setup, TrainState
from mjxnav.errors import ConfigError


def make(s: Setup) -> trainer.Trainer:
  """The PQN `Trainer` of a checked `Setup` (see `mjxnav.dqn.make_train`)."""
  cfg = s.config
  T, M = cfg.rollout_steps, cfg.minibatches
  E_dev = s.envs_per_device
  if E_dev % M:
    raise ConfigError(
        f'PQN splits each device\'s {E_dev} envs into minibatches={M} shares: num_envs / '
        'devices must be divisible by minibatches')
  apply = s.network.apply
  smdp = cfg.discount_mode == 'smdp'

  def init_one(key, shard):
    k_net, k_env, k_loop = jax.random.split(key, 3)
    params = s.init_params(k_net)
    zero = jnp.zeros((), jnp.int32)
    return TrainState(params=params, target_params=None, opt_state=s.optimizer.init(params),
                      buffer_state=None, env_state=s.reset_envs(k_env, shard), key=k_loop,
                      iteration=zero, updates=zero, last_sync=zero, fill=zero, episodes=zero)

  def rollout(params, env_state, key, eps, shard):
    def step(env_state, k):
      k_explore, k_rand = jax.random.split(k)
      obs = env_state.obs
      q = apply(params, obs)
      action = trainer.explore(s, q, eps, k_explore, k_rand, shard)
      nxt = jax.vmap(s.train_env.step)(env_state, action)
      item = make_item(obs, action, nxt, cfg.discount, smdp)
      return nxt, (item, q, trainer.episode_stats(nxt, item))

    return jax.lax.scan(step, env_state, jax.random.split(key, T))

  def minibatch(learner, batch):
    obs, action, target, valid = batch
    # Masked samples' frames are zeroed before the network: a faulted frame's NaN would
    # reach the gradient through the activations even at weight 0.
    obs = jnp.where(valid.reshape(valid.shape + (1,) * (obs.ndim - 1)) > 0, obs,
                    jnp.zeros_like(obs))
    params, opt_state, m = trainer.gradient_step(
        s, learner['params'], learner['opt_state'], q_loss, obs, action, target, valid, apply,
        cfg.huber_delta, AXIS)
    return {'params': params, 'opt_state': opt_state, 'updates': learner['updates'] + 1}, m

  def epoch(learner, data, key):
    """One pass over the rollout: M gradient steps, each on E/(n M) envs x T steps."""
    obs, action, target, valid = data
    if cfg.augment_hflip:
      key, k_flip = jax.random.split(key)
      obs, action = hflip_augment_obs(obs, action, k_flip, cfg.augment_hflip)
    order = jax.random.permutation(key, E_dev).reshape(M, E_dev // M)

    def take(idx):  # (T, E/(nM), ...) -> (T E/(nM), ...)
      pick = lambda x: x[:, idx].reshape((-1,) + x.shape[2:])
      return pick(obs), pick(action), pick(target), pick(valid)

    return jax.lax.scan(lambda l, idx: minibatch(l, take(idx)), learner, order)

  def act(ts: TrainState):
    """A rollout of every env and its Q(lambda) targets."""
    shard = jax.lax.axis_index(AXIS)
    key, k_roll, k_learn = jax.random.split(ts.key, 3)
    eps = linear_epsilon(cfg, ts.iteration.astype(jnp.float32) * cfg.steps_per_iteration)
    env_state, (items, q_t, stats) = rollout(ts.params, ts.env_state, k_roll, eps, shard)
    q_last = apply(ts.params, env_state.obs)
    target, valid = rollout_targets(items, q_t, q_last, cfg.td_lambda, cfg.reward_scale)
    stats = jax.tree.map(jnp.sum, stats)
    stats.update(epsilon=eps, q_acting=trainer.acting_q_mean(q_t) / cfg.reward_scale)
    ts = ts.replace(env_state=env_state, key=key, iteration=ts.iteration + 1,
                    episodes=ts.episodes + stats['episodes'].astype(jnp.int32))
    # Each device permutes its own envs; the gradients are summed over devices.
    if s.num_devices > 1:
      k_learn = jax.random.fold_in(k_learn, shard)
    return ts, (items['obs'], items['action'], target, valid, k_learn), stats

  def learn_part(ts: TrainState, data):
    """`epochs` passes of `minibatches` gradient steps over a rollout's data."""
    *batch, k_learn = data
    learner = {'params': ts.params, 'opt_state': ts.opt_state, 'updates': ts.updates}
    learner, lm = jax.lax.scan(lambda l, k: epoch(l, tuple(batch), k), learner,
                               jax.random.split(k_learn, cfg.epochs))
    return ts.replace(**learner), trainer.in_reward_units(cfg, jax.tree.map(jnp.mean, lm))

  def iteration(ts: TrainState, _):
    ts, data, stats = act(ts)
    ts, lm = learn_part(ts, data)
    return ts, {**lm, **stats, 'learning': jnp.float32(1.0)}

  # The two halves of an iteration, for profiles (`app.bench`): the rollout with its
  # targets, and the gradient steps on it.
  parts = {'act': lambda ts: act(ts)[:2], 'learn': lambda ts, data: learn_part(ts, data)[0]}
  rows = P(None, AXIS)  # (T, E) arrays: envs split over the devices
  return trainer.build(s, init_one, iteration, parts=parts,
                       data_spec=(rows, rows, rows, rows, P()))
