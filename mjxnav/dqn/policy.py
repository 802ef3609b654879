"""A trained Q-network as a behaviour: the greedy policy, and its evaluation."""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import jax
import jax.numpy as jnp

from mjxnav import config as config_lib
from mjxnav.dqn.checkpoint import check_compatible, load_policy
from mjxnav.dqn.config import DQNConfig
from mjxnav.dqn.evaluate import make_evaluate
from mjxnav.dqn.network import QNetwork, make_network
from mjxnav.envs.wrappers import EpisodeWrapper
from mjxnav.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class GreedyPolicy:
  """argmax_a Q(obs, a): a `mjxnav.hier.LowLevelPolicy` (stateless, unbatched)."""
  name: str
  network: QNetwork
  params: Any

  def init(self, key: jax.Array):
    del key
    return ()

  def act(self, pstate, obs, key):
    """obs: one observation (*obs_shape); returns (int32 scalar action, pstate)."""
    del key
    q = self.network.apply(self.params, obs)
    return jnp.argmax(q, axis=-1).astype(jnp.int32), pstate

  def q_values(self, obs):
    return self.network.apply(self.params, obs)


def greedy_policy(params, meta: dict, name: str | None = None) -> GreedyPolicy:
  """The greedy policy of `load_policy`'s (params, meta)."""
  cfg = config_lib.from_dict(DQNConfig, meta['config'])
  net = make_network(cfg, meta['num_actions'], len(meta['obs_shape']))
  return GreedyPolicy(name=name or f'dqn:{meta.get("env_name", "?")}', network=net,
                      params=params)


def evaluate_policy(env, policy_dir: str | os.PathLike, num_episodes: int = 256,
                    seed: int = 0, episode_length: int | None = None) -> dict:
  """Greedy evaluation of a saved policy (the CLI's `mjxnav eval`).

  Args:
    env: an env object (raw); checked against the checkpoint.
    policy_dir: run directory (see `load_policy`).
    num_episodes: episodes from fresh resets (`split(PRNGKey(seed), num_episodes)`).
    episode_length: time limit; None = the env's `episode_length` if it sets one
      explicitly (`config.episode_length`), else the policy's training limit.
  Returns:
    dict of floats: return_mean, return_std, success_rate, length_mean,
    collision_rate, fault_rate, plus env_steps (of the checkpoint) and checkpoint.
  """
  if num_episodes < 1:
    raise ConfigError(f'num_episodes must be >= 1, got {num_episodes}')
  params, meta = load_policy(policy_dir)
  check_compatible(meta, env)
  policy = greedy_policy(params, meta)
  own = getattr(getattr(env, 'config', None), 'episode_length', None)
  T = int(episode_length or own or meta['episode_length'])
  ev = make_evaluate(EpisodeWrapper(env, T, action_repeat=1), policy.network.apply, T)
  res = jax.jit(ev, static_argnums=2)(params, jax.random.PRNGKey(seed), int(num_episodes))
  out = {k: float(v) for k, v in jax.device_get(res).items()}
  out.update(env_steps=int(meta['env_steps']), checkpoint=meta['checkpoint'])
  return out
