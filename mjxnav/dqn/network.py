"""The Q-network (conv or MLP torso, dueling head), its optimizer and exploration."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from mjxnav.dqn.config import DQNConfig
from mjxnav.errors import ConfigError

# optax renamed tree_l2_norm to tree_norm in 0.2.5; support both.
tree_norm = getattr(optax.tree_utils, 'tree_norm', None) or optax.tree_utils.tree_l2_norm


class QNetwork(nn.Module):
  """Q-values of every action: conv or MLP torso, FC layer, dueling head.

  Attributes:
    num_actions: number of discrete actions A.
    obs_ndim: rank of ONE observation: 3 (H, W, C) or 2 (H, W) images take the conv
      torso, 1 (D,) vectors the MLP torso.
  Call: `obs` of shape (..., *obs_shape), uint8 (scaled by 1/255) or float; returns
    float32 Q of shape (..., A). With `return_parts=True` returns (q, v, a) where v is
    (..., 1) and a (..., A) is the raw advantage stream (Q = V + A - mean A).
  `layer_norm`: a LayerNorm before each torso ReLU (PQN's: it keeps Q-learning without
  a target network stable).
  """
  num_actions: int
  obs_ndim: int
  conv_features: Sequence[int] = (32, 64, 64)
  conv_kernels: Sequence[int] = (8, 4, 3)
  conv_strides: Sequence[int] = (4, 2, 1)
  mlp_features: Sequence[int] = (256, 256)
  hidden: int = 512
  dueling: bool = True
  layer_norm: bool = False
  compute_dtype: str = 'float32'

  @nn.compact
  def __call__(self, obs, return_parts: bool = False):
    dt = jnp.dtype(self.compute_dtype)
    lead = obs.shape[:obs.ndim - self.obs_ndim]
    x = obs.reshape((-1,) + obs.shape[len(lead):])
    if jnp.issubdtype(x.dtype, jnp.integer):
      x = x.astype(dt) / 255.0
    else:
      x = x.astype(dt)
    if self.obs_ndim == 2:
      x = x[..., None]
    act = (lambda y: nn.relu(nn.LayerNorm(dtype=dt)(y))) if self.layer_norm else nn.relu
    if self.obs_ndim >= 2:
      for f, k, s in zip(self.conv_features, self.conv_kernels, self.conv_strides):
        x = act(nn.Conv(int(f), (int(k), int(k)), (int(s), int(s)), padding='SAME',
                        dtype=dt)(x))
      x = x.reshape((x.shape[0], -1))
    else:
      for f in self.mlp_features:
        x = act(nn.Dense(int(f), dtype=dt)(x))
    x = act(nn.Dense(self.hidden, dtype=dt)(x))
    if self.dueling:
      # The head in float32: Q differences between actions are small against Q itself.
      out = nn.Dense(1 + self.num_actions)(x.astype(jnp.float32))
      v, a = out[:, :1], out[:, 1:]
      q = v + a - a.mean(axis=-1, keepdims=True)
    else:
      q = nn.Dense(self.num_actions)(x.astype(jnp.float32))
      v, a = jnp.zeros_like(q[:, :1]), q
    unflat = lambda t: t.reshape(lead + t.shape[1:])
    if return_parts:
      return unflat(q), unflat(v), unflat(a)
    return unflat(q)


def make_network(config: DQNConfig, num_actions: int, obs_ndim: int) -> QNetwork:
  """The `QNetwork` of `config` for `num_actions` and obs of rank `obs_ndim`."""
  if obs_ndim not in (1, 2, 3):
    raise ConfigError(f'observations must be vectors (D,) or images (H, W[, C]); '
                      f'got rank {obs_ndim}')
  return QNetwork(num_actions=int(num_actions), obs_ndim=int(obs_ndim),
                  conv_features=tuple(config.conv_features),
                  conv_kernels=tuple(config.conv_kernels),
                  conv_strides=tuple(config.conv_strides),
                  mlp_features=tuple(config.mlp_features), hidden=config.hidden,
                  dueling=config.dueling, layer_norm=config.use_layer_norm,
                  compute_dtype=config.compute_dtype)


def make_optimizer(config: DQNConfig) -> optax.GradientTransformation:
  """Global-norm gradient clipping, then Adam at a constant rate or one decaying
  linearly to 0 over the run's `total_updates` (`lr_decay`)."""
  rate = config.learning_rate
  if config.lr_decay == 'linear':
    rate = optax.linear_schedule(rate, 0.0, config.total_updates)
  return optax.chain(optax.clip_by_global_norm(config.max_grad_norm),
                     optax.adam(rate, eps=config.adam_eps))


def linear_epsilon(config: DQNConfig, env_steps: jax.Array) -> jax.Array:
  """Epsilon after `env_steps` (float32 scalar) env steps: linear decay, then constant."""
  if config.epsilon_decay_steps == 0:
    return jnp.float32(config.epsilon_end)
  frac = jnp.clip(env_steps / config.epsilon_decay_steps, 0.0, 1.0)
  return (config.epsilon_start + frac * (config.epsilon_end - config.epsilon_start)
          ).astype(jnp.float32)


def epsilon_greedy(q: jax.Array, eps: jax.Array, explore_u: jax.Array,
                   random_action: jax.Array) -> jax.Array:
  """int32 (E,) actions: `random_action` where `explore_u` < `eps`, else argmax of `q`.

  Args:
    q: float32 (E, A) Q-values; eps: float32 scalar.
    explore_u: float32 (E,) uniform draws; random_action: int32 (E,) uniform actions.
  """
  greedy = jnp.argmax(q, axis=-1).astype(jnp.int32)
  return jnp.where(explore_u < eps, random_action, greedy)
