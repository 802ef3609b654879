"""TD targets and losses of both learners: pure functions of batches (no state).

DQN: n-step windows of sampled replay sequences (`nstep_window`, `make_transitions`),
double-Q bootstraps and the masked Huber loss (`dqn_loss`). PQN: Q(lambda) returns of
a rollout in one reverse scan (`lambda_returns`) and the masked loss on them
(`q_loss`). Termination stops bootstrapping, truncation bootstraps from the last frame,
and a transition out of a reset step or a faulted one is masked (weight 0).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax

__all__ = ['double_q_select', 'Window', 'nstep_window', 'Transitions', 'make_transitions',
           'hflip_augment', 'hflip_augment_obs', 'dqn_loss', 'lambda_returns',
           'rollout_targets', 'q_loss']


def double_q_select(q_next_online: jax.Array, q_next_target: jax.Array) -> jax.Array:
  """Double-DQN bootstrap value: Q_target(s', argmax_a Q_online(s', a)).

  Args:
    q_next_online: float32 (B, A), the online network at s'.
    q_next_target: float32 (B, A), the target network at s'.
  Returns:
    float32 (B,).
  """
  a = jnp.argmax(q_next_online, axis=-1)
  return jnp.take_along_axis(q_next_target, a[..., None], axis=-1)[..., 0]


class Window(NamedTuple):
  """An n-step window: target = ret + boot_discount * Q(o_{t+boot_index})."""
  ret: jax.Array            # float32 (B,) discounted reward sum
  boot_discount: jax.Array  # float32 (B,) 0 after a termination
  boot_index: jax.Array     # int32 (B,) in [1, n]: where the bootstrap obs sits
  fault: jax.Array          # bool (B,) a step of the window faulted


def nstep_window(reward, discount, done, terminal, fault) -> Window:
  """n-step return of windows that stop at the first episode end.

  Item k of a window is the step taken from o_{t+k}. The window uses items
  0..m-1 where m is 1 + the index of the first `done` item (or n if none):
  ret = sum_{k<m} (prod_{j<k} discount_j) reward_k, and the bootstrap from o_{t+m} is
  discounted by prod_{j<m} discount_j, times 0 if item m-1 terminated (truncation and
  an open window bootstrap).

  Args:
    reward, discount, done, terminal, fault: float32 (B, n) per item (done = episode
      ended: termination or truncation; terminal = done and not truncation;
      discount = gamma or gamma**duration).
  Returns:
    `Window`.
  """
  done = done.astype(jnp.float32)
  # open_k: the window still runs at item k (no done among items < k).
  open_ = jnp.cumprod(jnp.concatenate([jnp.ones_like(done[:, :1]), 1.0 - done[:, :-1]],
                                      axis=-1), axis=-1)
  disc_before = jnp.cumprod(jnp.concatenate([jnp.ones_like(discount[:, :1]),
                                             discount[:, :-1]], axis=-1), axis=-1)
  ret = jnp.sum(open_ * disc_before * jnp.where(open_ > 0, reward, 0.0), axis=-1)
  m = jnp.sum(open_, axis=-1).astype(jnp.int32)  # in [1, n]
  last = m - 1
  take = lambda x, i: jnp.take_along_axis(x, i[:, None], axis=-1)[:, 0]
  boot_discount = take(disc_before, last) * take(discount, last) * (1.0 - take(terminal, last))
  any_fault = jnp.sum(open_ * fault, axis=-1) > 0
  return Window(ret, boot_discount, m, any_fault)


class Transitions(NamedTuple):
  """A sampled batch ready for the loss (B transitions)."""
  obs: jax.Array            # (B, *obs_shape), obs dtype
  action: jax.Array         # int32 (B,)
  ret: jax.Array            # float32 (B,)
  boot_discount: jax.Array  # float32 (B,)
  next_obs: jax.Array       # (B, *obs_shape)
  valid: jax.Array          # float32 (B,) 1 = use, 0 = masked (reset pair or fault)


def make_transitions(seq: dict[str, jax.Array], n_step: int) -> Transitions:
  """Transitions from sampled item sequences.

  Args:
    seq: the buffer's items with leading axes (B, n_step + 1): obs, action, reward,
      discount, done, terminal, skip, fault (see the module docstring).
    n_step: n.
  Returns:
    `Transitions`; masked samples have zeroed obs, next_obs and return so that no NaN
    of a faulted step can reach a gradient.
  """
  f = lambda k: seq[k][:, :n_step].astype(jnp.float32)
  w = nstep_window(f('reward'), f('discount'), f('done'), f('terminal'), f('fault'))
  valid = (seq['skip'][:, 0] == 0) & ~w.fault
  obs = seq['obs'][:, 0]
  if n_step == 1:
    next_obs = seq['obs'][:, 1]
  else:
    idx = w.boot_index.reshape((-1, 1) + (1,) * (seq['obs'].ndim - 2))
    next_obs = jnp.take_along_axis(seq['obs'], idx, axis=1)[:, 0]

  def clean(x):
    mask = valid.reshape((-1,) + (1,) * (x.ndim - 1))
    return jnp.where(mask, x, jnp.zeros_like(x))

  return Transitions(obs=clean(obs), action=seq['action'][:, 0].astype(jnp.int32),
                     ret=clean(w.ret), boot_discount=clean(w.boot_discount),
                     next_obs=clean(next_obs), valid=valid.astype(jnp.float32))


def hflip_augment(batch: Transitions, key: jax.Array, action_map) -> Transitions:
  """Mirrors each sample left-right with probability 1/2 (obs and next_obs flipped
  along the image width, the action replaced by `action_map[action]`).

  A mirrored transition is as valid as the original wherever the world's dynamics are
  mirror-symmetric: a Turtlebot's left and right turns swap (action_map (0, 2, 1));
  a meta-policy's choice of behaviour does not change (identity map), so a staircase
  seen turning one way teaches the other way too.

  Args:
    batch: `Transitions` with image obs (B, H, W[, C]).
    key: PRNG key for the B coin flips.
    action_map: int (A,) the mirrored action of each action.
  """
  flip = jax.random.bernoulli(key, 0.5, batch.action.shape)
  obs, action = _mirror(batch.obs, batch.action, flip, action_map)
  next_obs, _ = _mirror(batch.next_obs, batch.action, flip, action_map)
  return batch._replace(obs=obs, next_obs=next_obs, action=action)


def hflip_augment_obs(obs: jax.Array, action: jax.Array, key: jax.Array, action_map):
  """`hflip_augment` for (obs, action) samples with any leading axes: obs (..., H,
  W[, C]) of images, action int32 (...); each sample mirrored with probability 1/2.
  (A Q(lambda) target of a state is its mirror's too in a mirror-symmetric world.)"""
  return _mirror(obs, action, jax.random.bernoulli(key, 0.5, action.shape), action_map)


def _mirror(obs, action, flip, action_map):
  mask = flip.reshape(flip.shape + (1,) * (obs.ndim - flip.ndim))
  mirrored = jnp.where(mask, jnp.flip(obs, axis=flip.ndim + 1), obs)  # the width axis
  return mirrored, jnp.where(flip, jnp.asarray(action_map, jnp.int32)[action], action)


def dqn_loss(params, target_params, batch: Transitions, apply_fn: Callable,
             huber_delta: float, axis_name: str | None = None):
  """Masked double-DQN Huber loss (mean over valid samples).

  With `axis_name` (inside `shard_map`, `batch` = this device's samples) the means are
  over the valid samples of ALL devices (the count is `psum`-ed) and the values are this
  device's terms: `psum` of the loss, its gradient and aux over `axis_name` are those
  of the global batch.

  Returns:
    (loss float32 scalar, aux dict of float32 scalars: q_mean, td_abs, valid_frac).
  """
  q_next_online = jax.lax.stop_gradient(apply_fn(params, batch.next_obs))
  q_next_target = apply_fn(target_params, batch.next_obs)
  boot = double_q_select(q_next_online, q_next_target)
  target = jax.lax.stop_gradient(batch.ret + batch.boot_discount * boot)
  return q_loss(params, batch.obs, batch.action, target, batch.valid, apply_fn, huber_delta,
                axis_name)


# ------------------------------------------------------------------------------ PQN

def lambda_returns(r_t: jax.Array, discount_t: jax.Array, terminal_t: jax.Array,
                   cut_t: jax.Array, q_next_t: jax.Array, lambda_: float) -> jax.Array:
  """Q(lambda) returns of a rollout, time-major (T, ...), in one reverse scan.

    G_t = r_t + discount_t (1 - terminal_t) [(1 - l_t) q_next_t + l_t G_{t+1}]

  with l_t = lambda_, or 0 where `cut_t` (the episode ended at t, the next transition
  is masked, or t is the rollout's last): there G_t bootstraps from q_next_t alone.

  Args:
    r_t: float32 (T, ...) rewards of the steps taken from o_t.
    discount_t: float32 (T, ...) gamma, or gamma**duration for a meta-env.
    terminal_t: float32 (T, ...) 1 where the step ended the episode in a terminal state.
    cut_t: float32 (T, ...) 1 where the lambda chain must not continue past t.
    q_next_t: float32 (T, ...) max_a Q(o_{t+1}, a) under the current parameters.
    lambda_: the trace parameter in [0, 1].
  Returns:
    float32 (T, ...) G_t.
  """
  def step(g_tp1, x):
    r, d, term, cut, q_next = x
    # `where`, not products: a masked neighbour's value may be NaN (a faulted frame).
    boot = jnp.where(cut > 0, q_next, (1.0 - lambda_) * q_next + lambda_ * g_tp1)
    g = r + jnp.where(term > 0, 0.0, d * boot)
    return g, g

  _, g_t = jax.lax.scan(step, q_next_t[-1], (r_t, discount_t, terminal_t, cut_t, q_next_t),
                        reverse=True)
  return g_t


def rollout_targets(items: dict[str, jax.Array], q_t: jax.Array, q_last: jax.Array,
                    lambda_: float, reward_scale: float = 1.0):
  """Targets and mask of a rollout of trajectory items (`replay.make_item`).

  Args:
    items: time-major (T, E) reward, discount, done, terminal, skip, fault.
    q_t: float32 (T, E, A) Q(o_t) as computed when acting (the parameters do not change
      within a rollout, so these are the current Q-values).
    q_last: float32 (E, A) Q(o_T), the observation after the rollout.
    lambda_, reward_scale: as in `DQNConfig` (rewards x reward_scale).
  Returns:
    (G_t float32 (T, E), valid float32 (T, E)): transition t is valid unless o_t was a
    terminal frame being reset (`skip`) or its step faulted.
  """
  q_next = jnp.concatenate([q_t[1:], q_last[None]]).max(-1)
  fault = items['fault'].astype(jnp.float32)
  valid = (1.0 - items['skip'].astype(jnp.float32)) * (1.0 - fault)
  next_masked = jnp.concatenate([1.0 - valid[1:], jnp.ones_like(valid[:1])])
  cut = jnp.maximum(items['done'].astype(jnp.float32), next_masked)
  g = lambda_returns(items['reward'] * reward_scale, items['discount'], items['terminal'],
                     cut, q_next, lambda_)
  return jnp.where(valid > 0, g, 0.0), valid


def q_loss(params, obs, action, target, valid, apply_fn: Callable, huber_delta: float,
           axis_name: str | None = None):
  """Masked Huber loss of Q(o, a) against fixed targets (mean over valid samples).

  Args:
    obs: (B, *obs_shape); action: int32 (B,); target, valid: float32 (B,).
    axis_name: inside `shard_map`, the device axis: the count of valid samples is
      summed over devices, so `psum` of the loss and gradient is the global mean's.
  Returns:
    (loss float32 scalar, aux dict of float32 scalars: q_mean, td_abs, valid_frac).
  """
  q = apply_fn(params, obs)
  q_sa = jnp.take_along_axis(q, action[:, None], axis=-1)[:, 0]
  td = jnp.where(valid > 0, jax.lax.stop_gradient(target) - q_sa, 0.0)
  count = valid.sum()
  size = valid.shape[0]
  if axis_name is None:
    valid_frac = valid.mean()
  else:
    count = jax.lax.psum(count, axis_name)
    valid_frac = valid.sum() / (size * jax.lax.axis_size(axis_name))
  count = jnp.maximum(count, 1.0)
  loss = jnp.sum(valid * optax.huber_loss(td, delta=huber_delta)) / count
  return loss, {'q_mean': jnp.sum(valid * q_sa) / count, 'td_abs': jnp.sum(jnp.abs(td)) / count,
                'valid_frac': valid_frac}
