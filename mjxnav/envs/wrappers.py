"""Wrappers for training: episode limits from brax, and an auto-reset that keeps every
frame exactly once in a replay buffer.

brax's `AutoResetWrapper` replaces the terminal observation by the first observation
of the next episode *in the same step*, so the final frame of a truncated episode is
lost and cannot be bootstrapped from. `AutoResetNextStep` resets one step later: the
step after `done` returns the cached first state of the episode, flagged
`info['reset_step'] = 1`. A trajectory then reads

    o_0 a_0 r_0 | o_1 ... | o_T (done) | o_0' (reset_step) | o_1' ...

and the pair (o_T, o_0') is the only one a learner must skip. One step per episode is
spent on the reset.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjxnav import _mjx  # noqa: F401  (before brax, which imports mjx loudly)
from brax.envs import base as brax_base  # noqa: E402
from brax.envs.wrappers import training as brax_training
from mjxnav.errors import ConfigError

State = brax_base.State


class EpisodeWrapper(brax_training.EpisodeWrapper):
  """brax's EpisodeWrapper (time limit -> `info['truncation']`), plus one rule.

  An env may end an episode that a value learner should still bootstrap through (the
  Turtlebot reaching its goal: the course simply ends there). It says so with
  `info['end_bootstraps'] = 1` on that step, and we report the step as truncated.
  """

  def step(self, state: State, action: jax.Array) -> State:
    state = super().step(state, action)
    if 'end_bootstraps' in state.info:
      state.info['truncation'] = jnp.maximum(
          state.info['truncation'], state.info['end_bootstraps'] * state.done)
    return state

__all__ = ['EpisodeWrapper', 'AutoResetNextStep', 'wrap_for_training', 'refresh_starts']


class AutoResetNextStep(brax_base.Wrapper):
  """Resets on the step after `done`, to the episode's cached first state.

  Like brax's AutoResetWrapper, each env restarts from the state its first `reset`
  produced (randomised across envs by their keys, fixed per env).
  Adds `info['reset_step']` (float32): 1.0 on a step that performed the reset.
  """

  def reset(self, rng: jax.Array) -> State:
    state = self.env.reset(rng)
    state.info['reset_step'] = jnp.zeros_like(state.reward)
    first = state.replace(info=dict(state.info))
    state.info['first_state'] = first
    return state

  def step(self, state: State, action: jax.Array) -> State:
    first = state.info['first_state']
    inner = state.replace(info={k: v for k, v in state.info.items() if k != 'first_state'})
    stepped = self.env.step(inner, action)
    stepped.info['reset_step'] = jnp.zeros_like(stepped.reward)
    restart = first.replace(info=dict(first.info))
    restart.info['reset_step'] = jnp.ones_like(first.reward)
    # Keep the running episode metrics' structure; they restart at zero anyway.
    done = state.done.astype(bool)

    def pick(a, b):
      cond = jnp.reshape(done, done.shape + (1,) * (a.ndim - done.ndim))
      return jnp.where(cond, a, b)

    out = jax.tree.map(pick, restart, stepped)
    out.info['first_state'] = first
    return out


def refresh_starts(state: State, fresh: State) -> State:
  """`state` (of `AutoResetNextStep`) whose later episodes start from `fresh`'s first
  states (a new reset of the same envs, e.g. `jax.vmap(env.reset)(new_keys)`): running
  episodes go on as they are; the next reset of each env plays its fresh start."""
  info = dict(state.info)
  info['first_state'] = fresh.info['first_state']
  return state.replace(info=info)


def wrap_for_training(env: brax_base.Env, episode_length: int) -> brax_base.Env:
  """Episode limit (truncation, `info['truncation']`) plus next-step auto-reset.

  The result is unbatched; vmap `reset` and `step` over envs.
  """
  if episode_length < 1:
    raise ConfigError(f'episode_length must be >= 1, got {episode_length}')
  return AutoResetNextStep(EpisodeWrapper(env, episode_length, action_repeat=1))
