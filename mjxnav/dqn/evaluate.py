"""Greedy evaluation of a Q-network: fresh episodes, split over the devices."""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from jax.sharding import PartitionSpec as P

from mjxnav import distributed
from mjxnav.distributed import AXIS


def info_or_zero(state, k):
  """`state.info[k]`, or zeros shaped like the reward where the env has no such key."""
  return state.info[k] if k in state.info else jnp.zeros_like(state.reward)


def make_evaluate(eval_env, apply_fn: Callable, episode_length: int, mesh=None) -> Callable:
  """A greedy evaluation function (not jitted) for one agent, episodes split over devices.

  Args:
    eval_env: env with episode limit and no auto-reset (`EpisodeWrapper(env, T, 1)`).
    apply_fn: `(params, obs (N, *obs_shape)) -> q (N, A)`.
    episode_length: T, the scan length (every episode ends by then).
    mesh: the device mesh (default `distributed.make_mesh()`, every device): the
      episodes are split over its devices (`shard_map`; params replicated).
  Returns:
    `evaluate(params, key, num_episodes) -> metrics`: `num_episodes` fresh resets from
    `split(key, num_episodes)`, greedy actions, finished episodes frozen; float32
    scalars return_mean, return_std, success_rate (episodes with any `success`),
    length_mean, collision_rate, fault_rate. The episodes do not depend on the
    number of devices (a count that does not divide is padded, the padding dropped).
  """
  mesh = mesh if mesh is not None else distributed.make_mesh()
  n_dev = distributed.shard_count(mesh)
  apply = apply_fn

  def episodes(params, keys):
    """Per-episode (return, length, success, collision, fault), float32 (N,) each."""
    num = keys.shape[0]
    state = jax.vmap(eval_env.reset)(keys)
    zeros = jnp.zeros((num,), jnp.float32)
    carry0 = (state, jnp.ones((num,), bool), zeros, zeros, zeros, zeros, zeros)

    def step(carry, _):
      state, active, ret, length, success, collision, fault = carry
      action = jnp.argmax(apply(params, state.obs), axis=-1).astype(jnp.int32)
      nxt = jax.vmap(eval_env.step)(state, action)
      a = active.astype(jnp.float32)
      ret = ret + a * jnp.nan_to_num(nxt.reward)
      length = length + a
      success = jnp.maximum(success, a * info_or_zero(nxt, 'success'))
      collision = jnp.maximum(collision, a * info_or_zero(nxt, 'collision'))
      fault = jnp.maximum(fault, a * (info_or_zero(nxt, 'fault') > 0))
      # Freeze finished episodes so that nothing runs on past a terminal state.
      keep = lambda new, old: jnp.where(
          active.reshape(active.shape + (1,) * (new.ndim - 1)), new, old)
      state = jax.tree.map(keep, nxt, state)
      active = active & (nxt.done == 0)
      return (state, active, ret, length, success, collision, fault), None

    (_, _, ret, length, success, collision, fault), _ = jax.lax.scan(
        step, carry0, None, length=episode_length)
    return ret, length, success, collision, fault

  sharded = distributed.shard_map(episodes, mesh, in_specs=(P(), P(AXIS)),
                                  out_specs=P(AXIS))

  def evaluate_one(params, key, num_episodes):
    keys = jax.random.split(key, num_episodes)
    pad = (-num_episodes) % n_dev
    if pad:
      keys = jnp.concatenate([keys, jnp.zeros((pad,) + keys.shape[1:], keys.dtype)])
    ret, length, success, collision, fault = (
        x[:num_episodes] for x in sharded(params, keys))
    return {'return_mean': ret.mean(), 'return_std': ret.std(),
            'success_rate': success.mean(), 'length_mean': length.mean(),
            'collision_rate': collision.mean(), 'fault_rate': fault.mean()}

  return evaluate_one
