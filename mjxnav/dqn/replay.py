"""Trajectory items and the on-device replay buffer (flashbax).

Item t of an env is (o_t, a_t, r_t, discount_t, done_t, terminal_t, skip_t, fault_t),
where r/done/... come from the step taken with a_t (see the package docstring). Both
learners make the same items: DQN stores them in a flashbax trajectory buffer and
samples n-step windows; PQN keeps one rollout of them.
"""

from __future__ import annotations

import flashbax as fbx
import jax
import jax.numpy as jnp

from mjxnav.dqn.evaluate import info_or_zero


def make_item(obs: jax.Array, action: jax.Array, nxt, gamma: float, smdp: bool) -> dict:
  """The trajectory item of the step taken with `action` from `obs`, which gave `nxt`.

  Args:
    obs: (..., *obs_shape) the observation acted on; action: int (...).
    nxt: the wrapped env's State after the step (`wrappers.wrap_for_training`).
    gamma: the discount; smdp: discount by gamma**info['duration'] (a meta-env).
  Returns:
    dict of obs, int32 action, and float32 reward, discount, done, terminal, skip, fault.
  """
  if smdp:
    disc = jnp.float32(gamma) ** nxt.info['duration'].astype(jnp.float32)
  else:
    disc = jnp.full(nxt.reward.shape, gamma, jnp.float32)
  done = nxt.done.astype(jnp.float32)
  trunc = nxt.info['truncation'].astype(jnp.float32)
  return {
      'obs': obs, 'action': action.astype(jnp.int32),
      'reward': nxt.reward.astype(jnp.float32), 'discount': disc.astype(jnp.float32),
      'done': done, 'terminal': done * (1.0 - trunc),
      'skip': nxt.info['reset_step'].astype(jnp.float32),
      'fault': (info_or_zero(nxt, 'fault') > 0).astype(jnp.float32),
  }


def make_buffer(rows: int, batch: int, n_step: int, steps_per_row: int):
  """A flashbax trajectory buffer of `rows` envs x `steps_per_row` items each, sampling
  `batch` sequences of n_step + 1 items (period 1)."""
  return fbx.make_trajectory_buffer(
      add_batch_size=rows, sample_batch_size=batch, sample_sequence_length=n_step + 1,
      period=1, min_length_time_axis=n_step + 1, max_length_time_axis=steps_per_row)
