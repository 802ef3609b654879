"""Double dueling DQN for thousands of envs at once, everything on the device.

One learner serves both the Turtlebot behaviours (from pixels) and the meta-policy
(the meta-env is just another discrete-action env). `make_train(env, config)` returns a
`Trainer` whose jitted `run_chunk(ts)` runs `iterations_per_chunk` iterations of

    vmapped epsilon-greedy acting over num_envs -> env.step -> replay add
    -> K gradient updates (after burn-in) -> hard target sync when due

as one `lax.scan`, with the `TrainState` buffers donated: no host round-trip per step.
The host loop (logging, evaluation, checkpoints) is `mjxnav.runner.train`.

## Method (paper defaults)
The paper (Salman et al., "Implementation Details") trains one double dueling DQN
with 3 conv + 2 fully connected layers, Adam (lr 0.00025), discount 0.99, gradient
clipping at 1, replay of 1,000,000 transitions with a burn-in of 50,000 steps, a
target network "updated every 10,000 time steps" and decaying epsilon-greedy. Here:

- Network (`QNetwork`): uint8 pixels are stored as uint8 and scaled to [0, 1] inside
  the network. Image obs (rank 3, or rank 2 = one channel) go through 3 conv layers
  (`conv_features/kernels/strides`, Nature-DQN 32/64/64, 8/4/3, 4/2/1, SAME padding
  so small images work), vector obs (rank 1, e.g. LIDAR) through an MLP
  (`mlp_features`). Then FC 1 (`hidden` units, ReLU) and FC 2, the dueling head:
  one dense layer giving V (1) and A (num_actions), Q = V + A - mean_a A.
- Double DQN: a* = argmax_a Q_online(s', a), target r + gamma Q_target(s', a*).
  Huber loss (`huber_delta`), `optax.clip_by_global_norm(max_grad_norm)` then Adam.
  `reward_scale` multiplies rewards in the TD target only: with the paper's rewards
  (+5 a step, -200 a crash) most TD errors exceed a Huber delta of 1, so the loss is
  ~L1; a scale of 0.01 keeps them in its quadratic part. Q-values are then in scaled
  units (the logged q_mean / q_acting are divided back); greedy actions are unchanged.
- `augment_hflip` (off by default): each sampled transition is mirrored left-right
  with probability 1/2, its image obs flipped and its action mapped to the mirrored
  world's (`hflip_augment`). For worlds that are mirror-symmetric; the paper has none.
- Termination (`done` and not `truncation`) stops bootstrapping; time limits
  (`info['truncation']`, brax's EpisodeWrapper) bootstrap from the last frame.
- `n_step` > 1: n-step returns from sampled sequences of n+1 items, stopping at the
  first episode end in the window.
- `discount_mode='smdp'` (meta-env): each transition is discounted by
  gamma**info['duration'] (the low-level steps actually run) instead of gamma.
- Epsilon decays linearly per ENV step from `epsilon_start` to `epsilon_end` over
  `epsilon_decay_steps` env steps (summed over envs).

## Many envs versus the paper's single env
All schedules count ENV steps summed over the `num_envs` parallel envs: one iteration
is num_envs env steps. `burn_in` (50,000) is the number of transitions in replay before
learning starts, as in the paper. Each iteration then does K = `updates_per_iteration`
gradient updates of B = `batch_size` sampled transitions, so the replay ratio is
K * B / num_envs samples per env step (defaults: 8 * 512 / 1024 = 4; a single-env DQN
updating every step with batch 32 has 32, Nature DQN 8).

The target period is counted in GRADIENT UPDATES (`target_update_period`): the
paper's "10,000 time steps" were 10,000 updates of a single-env learner. Counted in env
steps at thousands of envs it would sync every few updates, which made the greedy policy
collapse in the measured probe (shared/FINDINGS.md: 10k env steps = ~10 updates at 2,048
envs -> success 0.49 then 0; 500-2,000 updates between syncs learned). The default 2,000
updates sits in that measured range (at the defaults 250 iterations = 256,000 env
steps); 10,000 would make learning several times slower at these replay ratios.

## Replay on the device
A flashbax trajectory buffer with `add_batch_size = num_envs` stores each frame once:
item t of an env is (o_t, a_t, r_t, discount_t, done_t, terminal_t, skip_t, fault_t)
where r/done/... come from the step taken with a_t, and sampled sequences of
`n_step + 1` items give o_{t+1} from the next item. With next-step auto-reset
(`mjxnav.envs.wrappers`) the only pair to skip is terminal obs -> reset obs: item t is
masked when the step it took was a reset (`skip_t = info['reset_step']` of the result)
or any step of its window faulted (`info['fault']`: blown-up physics). Masked samples
have weight 0 and their obs/rewards are zeroed before the network, so no NaN or junk
from a fault can reach a gradient.

Memory: 1,000,000 frames of 64x48x3 uint8 = 9.2 GB (plus ~30 bytes per item of
scalars): fits an 80 GB card. `replay_size=None` resolves to 1,000,000 on an
accelerator and 100,000 on CPU. The buffer is (num_envs, replay_size // num_envs, ...)
so its leading axis, like the env batch, is split over devices (below).

## Several seeds
`num_seeds` > 1 vmaps independent agents (own params, buffer, envs, keys) in one run:
every `TrainState` leaf and every metric then has a leading seed axis.

## Several devices (docs/SCALING.md)
`make_train(env, config, mesh)` runs everything under `jax.shard_map` over a one-axis
mesh (`mjxnav.distributed.make_mesh()`: every device, of every process; one device is
a 1-device mesh, the same code). Device d of n steps the envs of global indices
[d E/n, (d+1) E/n) and owns their rows of the buffer (the leaves of `env_state` and
`buffer_state.experience` are sharded on the env axis; everything else, params and
optimizer state included, is replicated). Each update, every device samples B/n
transitions from its own rows (key `fold_in(k, d)`), computes the gradient of its
share of the global-batch loss (sums divided by the valid count `psum`-ed over
devices) and the gradients are `psum`-ed: the sum is the gradient of the mean loss over
all n * B/n samples, so every device applies the same clipped Adam step and the params
stay identical. Random draws per env (resets, exploration) are drawn for all E envs
from the replicated key and each device keeps its rows, so they do not depend on n;
only which transitions are sampled does (n = 1 reproduces the single-device run
bit for bit). `num_envs` and `batch_size` must divide by n (ConfigError).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Literal, NamedTuple, Sequence

import flashbax as fbx
import flax.linen as nn
import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jax.sharding import NamedSharding, PartitionSpec as P

from mjxnav import distributed
from mjxnav.distributed import AXIS
from mjxnav.envs.wrappers import EpisodeWrapper, wrap_for_training
from mjxnav.errors import ConfigError

__all__ = [
    'DQNConfig', 'QNetwork', 'make_evaluate', 'TrainState', 'Trainer', 'make_train', 'make_network',
    'make_optimizer', 'double_q_select', 'nstep_window', 'make_transitions', 'hflip_augment',
    'dqn_loss',
    'linear_epsilon',
]

DEFAULT_EPISODE_LENGTH = 1000

# optax renamed tree_l2_norm to tree_norm in 0.2.5; support both.
_tree_norm = getattr(optax.tree_utils, 'tree_norm', None) or optax.tree_utils.tree_l2_norm


@dataclasses.dataclass(frozen=True)
class DQNConfig:
  """Hyper-parameters of `make_train` (paper defaults where the paper gives one).

  Schedules (`total_steps`, `burn_in`, `epsilon_decay_steps`, `eval_every`,
  `checkpoint_every`) count env steps summed over envs (per seed); the target period
  counts gradient updates. See the module docstring.
  """
  # Schedule (env steps).
  total_steps: int = 10_000_000
  num_envs: int = 1024
  iterations_per_chunk: int = 100
  episode_length: int | None = None  # None: the env's `episode_length`, else 1000
  # Replay.
  replay_size: int | None = None     # None: 1,000,000 on an accelerator, 100,000 on CPU
  burn_in: int = 50_000
  batch_size: int = 512
  updates_per_iteration: int = 8
  n_step: int = 1
  # Learning.
  learning_rate: float = 2.5e-4
  adam_eps: float = 1e-8
  max_grad_norm: float = 1.0
  huber_delta: float = 1.0
  reward_scale: float = 1.0          # rewards x this in the TD target (Q in scaled units)
  discount: float = 0.99
  discount_mode: Literal['step', 'smdp'] = 'step'
  target_update_period: int = 2_000  # gradient updates between hard target syncs
  # Mirror augmentation of image obs: () = off; else action k becomes
  # augment_hflip[k] in a left-right mirrored world (see `hflip_augment`).
  augment_hflip: tuple[int, ...] = ()
  # Exploration.
  epsilon_start: float = 1.0
  epsilon_end: float = 0.05
  epsilon_decay_steps: int = 1_000_000
  # Network.
  conv_features: tuple[int, ...] = (32, 64, 64)
  conv_kernels: tuple[int, ...] = (8, 4, 3)
  conv_strides: tuple[int, ...] = (4, 2, 1)
  mlp_features: tuple[int, ...] = (256, 256)
  hidden: int = 512
  dueling: bool = True
  # 'bfloat16': conv/dense math in bf16 (params, optimizer state and Q outputs stay
  # float32). On an H100 it did not speed up pixel training at 2,048 envs (151k vs
  # 150k env-steps/s, docs/PERFORMANCE.md): the network is not what limits it there.
  compute_dtype: Literal['float32', 'bfloat16'] = 'float32'
  # Runs (mjxnav.runner; `make_train` itself takes its key from `Trainer.init`).
  seed: int = 0
  num_seeds: int = 1
  eval_every: int = 500_000
  eval_episodes: int = 256
  # What makes an evaluation the best so far (checkpoints/best): 'success' ranks by
  # success rate, then mean return; 'return' by mean return, then success rate. The
  # return also ranks how far the failed episodes got (docs/RESULTS.md).
  best_by: Literal['success', 'return'] = 'success'
  checkpoint_every: int = 1_000_000
  keep_checkpoints: int = 3
  save_replay: bool = False

  def __post_init__(self):
    def need(ok, msg):
      if not ok:
        raise ConfigError(msg)

    def integer(name, lo):
      v = getattr(self, name)
      need(isinstance(v, (int, np.integer)) and not isinstance(v, bool),
           f'{name} must be an integer, got {v!r}')
      need(v >= lo, f'{name} must be >= {lo}, got {v}')

    for name, lo in [('total_steps', 1), ('num_envs', 1), ('iterations_per_chunk', 1),
                     ('burn_in', 0), ('batch_size', 1), ('updates_per_iteration', 1),
                     ('n_step', 1), ('target_update_period', 1),
                     ('epsilon_decay_steps', 0), ('hidden', 1), ('num_seeds', 1),
                     ('eval_every', 1), ('eval_episodes', 1), ('checkpoint_every', 1),
                     ('keep_checkpoints', 1)]:
      integer(name, lo)
    if self.episode_length is not None:
      integer('episode_length', 1)
    if self.replay_size is not None:
      integer('replay_size', 1)
      self.check_replay(self.replay_size)
    for name in ('learning_rate', 'adam_eps', 'max_grad_norm', 'huber_delta', 'reward_scale'):
      v = getattr(self, name)
      need(isinstance(v, (int, float)) and math.isfinite(v) and v > 0,
           f'{name} must be a positive number, got {v!r}')
    need(0.0 <= self.discount <= 1.0, f'discount must be in [0, 1], got {self.discount}')
    need(self.compute_dtype in ('float32', 'bfloat16'),
         f"compute_dtype must be 'float32' or 'bfloat16', got {self.compute_dtype!r}")
    need(self.best_by in ('success', 'return'),
         f"best_by must be 'success' or 'return', got {self.best_by!r}")
    need(self.discount_mode in ('step', 'smdp'),
         f"discount_mode must be 'step' or 'smdp', got {self.discount_mode!r}")
    for name in ('epsilon_start', 'epsilon_end'):
      v = getattr(self, name)
      need(0.0 <= v <= 1.0, f'{name} must be in [0, 1], got {v}')
    n = len(self.conv_features)
    need(n >= 1 and len(self.conv_kernels) == n and len(self.conv_strides) == n,
         'conv_features, conv_kernels and conv_strides must be non-empty and of equal '
         f'length, got {self.conv_features}, {self.conv_kernels}, {self.conv_strides}')
    need(sorted(self.augment_hflip) == list(range(len(self.augment_hflip))),
         'augment_hflip must be empty or a permutation of 0..num_actions-1 (the action '
         f'each action becomes in the mirrored world), got {self.augment_hflip}')
    need(all(int(v) >= 1 for v in (*self.conv_features, *self.conv_kernels,
                                   *self.conv_strides, *self.mlp_features)),
         'conv and mlp sizes must be >= 1')

  def check_replay(self, replay_size: int) -> None:
    """Raises ConfigError unless `replay_size` fits the batch, burn-in and envs."""
    if replay_size < self.batch_size:
      raise ConfigError(f'replay_size ({replay_size}) is smaller than batch_size '
                        f'({self.batch_size}); raise replay_size or lower batch_size')
    per_env = replay_size // self.num_envs
    if per_env < self.n_step + 2:
      raise ConfigError(
          f'replay_size ({replay_size}) holds {per_env} steps per env for num_envs='
          f'{self.num_envs}; need >= n_step + 2 = {self.n_step + 2}: raise replay_size '
          'or lower num_envs')
    if self.burn_in > replay_size:
      raise ConfigError(f'burn_in ({self.burn_in}) exceeds replay_size ({replay_size}); '
                        'lower burn_in or raise replay_size')

  def check_devices(self, num_devices: int) -> None:
    """Raises ConfigError unless `num_envs` and `batch_size` divide by `num_devices`
    (each device steps num_envs / n envs and samples batch_size / n transitions)."""
    n = int(num_devices)
    for name, what in (('num_envs', 'steps'), ('batch_size', 'samples')):
      v = getattr(self, name)
      if v % n:
        up = -(-v // n) * n
        raise ConfigError(
            f'{name} ({v}) must be divisible by the number of devices ({n}): each device '
            f'{what} {name} / {n}. Set {name}={up} (or another multiple of {n}), or use '
            'fewer devices (CUDA_VISIBLE_DEVICES, or make_train(..., mesh='
            'distributed.make_mesh(k)))')

  def resolved_replay_size(self, backend: str | None = None) -> int:
    if self.replay_size is not None:
      return self.replay_size
    backend = backend or jax.default_backend()
    size = 100_000 if backend == 'cpu' else 1_000_000
    self.check_replay(size)
    return size

  @property
  def steps_per_iteration(self) -> int:
    return self.num_envs

  @property
  def steps_per_chunk(self) -> int:
    return self.num_envs * self.iterations_per_chunk

  @property
  def replay_ratio(self) -> float:
    """Sampled transitions per env step: K * B / num_envs."""
    return self.updates_per_iteration * self.batch_size / self.num_envs


# Config fields that may differ when a run is resumed (they do not change what was
# computed so far, nor any array shape).
RESUMABLE_FIELDS = ('total_steps', 'eval_every', 'eval_episodes', 'checkpoint_every',
                    'keep_checkpoints', 'save_replay')


# ----------------------------------------------------------------------------- network

class QNetwork(nn.Module):
  """Q-values of every action: conv or MLP torso, FC layer, dueling head.

  Attributes:
    num_actions: number of discrete actions A.
    obs_ndim: rank of ONE observation: 3 (H, W, C) or 2 (H, W) images take the conv
      torso, 1 (D,) vectors the MLP torso.
  Call: `obs` of shape (..., *obs_shape), uint8 (scaled by 1/255) or float; returns
    float32 Q of shape (..., A). With `return_parts=True` returns (q, v, a) where v is
    (..., 1) and a (..., A) is the raw advantage stream (Q = V + A - mean A).
  """
  num_actions: int
  obs_ndim: int
  conv_features: Sequence[int] = (32, 64, 64)
  conv_kernels: Sequence[int] = (8, 4, 3)
  conv_strides: Sequence[int] = (4, 2, 1)
  mlp_features: Sequence[int] = (256, 256)
  hidden: int = 512
  dueling: bool = True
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
    if self.obs_ndim >= 2:
      for f, k, s in zip(self.conv_features, self.conv_kernels, self.conv_strides):
        x = nn.relu(nn.Conv(int(f), (int(k), int(k)), (int(s), int(s)), padding='SAME',
                            dtype=dt)(x))
      x = x.reshape((x.shape[0], -1))
    else:
      for f in self.mlp_features:
        x = nn.relu(nn.Dense(int(f), dtype=dt)(x))
    x = nn.relu(nn.Dense(self.hidden, dtype=dt)(x))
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
                  dueling=config.dueling, compute_dtype=config.compute_dtype)


def make_optimizer(config: DQNConfig) -> optax.GradientTransformation:
  """Global-norm gradient clipping, then Adam."""
  return optax.chain(optax.clip_by_global_norm(config.max_grad_norm),
                     optax.adam(config.learning_rate, eps=config.adam_eps))


def linear_epsilon(config: DQNConfig, env_steps: jax.Array) -> jax.Array:
  """Epsilon after `env_steps` (float32 scalar) env steps: linear decay, then constant."""
  if config.epsilon_decay_steps == 0:
    return jnp.float32(config.epsilon_end)
  frac = jnp.clip(env_steps / config.epsilon_decay_steps, 0.0, 1.0)
  return (config.epsilon_start + frac * (config.epsilon_end - config.epsilon_start)
          ).astype(jnp.float32)


# ------------------------------------------------------------------------- TD targets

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
  mask = flip.reshape((-1,) + (1,) * (batch.obs.ndim - 1))
  mirror = lambda x: jnp.where(mask, jnp.flip(x, axis=2), x)
  action = jnp.where(flip, jnp.asarray(action_map, jnp.int32)[batch.action], batch.action)
  return batch._replace(obs=mirror(batch.obs), next_obs=mirror(batch.next_obs), action=action)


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
  q = apply_fn(params, batch.obs)
  q_sa = jnp.take_along_axis(q, batch.action[:, None], axis=-1)[:, 0]
  q_next_online = jax.lax.stop_gradient(apply_fn(params, batch.next_obs))
  q_next_target = apply_fn(target_params, batch.next_obs)
  boot = double_q_select(q_next_online, q_next_target)
  target = jax.lax.stop_gradient(batch.ret + batch.boot_discount * boot)
  td = jnp.where(batch.valid > 0, target - q_sa, 0.0)
  count = batch.valid.sum()
  size = batch.valid.shape[0]
  if axis_name is None:
    valid_frac = batch.valid.mean()
  else:
    count = jax.lax.psum(count, axis_name)
    valid_frac = batch.valid.sum() / (size * jax.lax.axis_size(axis_name))
  count = jnp.maximum(count, 1.0)
  loss = jnp.sum(batch.valid * optax.huber_loss(td, delta=huber_delta)) / count
  aux = {'q_mean': jnp.sum(batch.valid * q_sa) / count,
         'td_abs': jnp.sum(jnp.abs(td)) / count,
         'valid_frac': valid_frac}
  return loss, aux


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

  def info_or_zero(state, k):
    return state.info[k] if k in state.info else jnp.zeros_like(state.reward)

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


# ---------------------------------------------------------------------- train state

@flax.struct.dataclass
class TrainState:
  """Everything `run_chunk` carries (one seed; a leading seed axis if num_seeds > 1).

  Counters are int32 scalars: `iteration` (env steps = iteration * num_envs),
  `updates` (gradient updates), `last_sync` (`updates` at the last target sync),
  `fill` (iterations added to the buffer since it was (re)started: learning starts
  when fill >= the burn-in iterations), `episodes` (finished training episodes).
  """
  params: Any
  target_params: Any
  opt_state: Any
  buffer_state: Any
  env_state: Any
  key: jax.Array
  iteration: jax.Array
  updates: jax.Array
  last_sync: jax.Array
  fill: jax.Array
  episodes: jax.Array


@dataclasses.dataclass(frozen=True)
class Trainer:
  """What `make_train` builds. Call `init`, then `run_chunk` repeatedly.

  Attributes:
    config: the `DQNConfig`.
    env: the raw env; `train_env` = `wrap_for_training(env, episode_length)`;
      `eval_env` = EpisodeWrapper only (no auto-reset).
    network: the `QNetwork`; `apply(params, obs) -> q`.
    obs_shape, obs_dtype, num_actions: the env's.
    replay_size, episode_length, start_iterations: resolved values (start_iterations =
      iterations of burn-in before learning).
    buffer: the flashbax buffer of ONE device (num_envs / n rows, batch_size / n
      samples); on one device, the whole buffer.
    mesh, num_devices: the device mesh (axis `distributed.AXIS`) and its size n.
    state_sharding: a `TrainState` of `NamedSharding`s: `env_state` and
      `buffer_state.experience` split on the env axis, every other leaf replicated.
    init: jitted `(key) -> TrainState` (laid out as `state_sharding`).
    run_chunk: jitted, donating `(ts) -> (ts, metrics)`; metrics is a dict of float32
      scalars (per seed): means over the chunk's iterations (loss etc. over learning
      iterations only) and episode statistics of episodes finished in the chunk.
    evaluate: jitted `(params, key, num_episodes) -> metrics` (num_episodes static):
      greedy episodes from fresh resets; float32 return_mean, return_std,
      success_rate, length_mean, collision_rate, fault_rate (per seed).
    policy_q: jitted `(params, obs) -> q` (batched obs).
  """
  config: DQNConfig
  env: Any
  train_env: Any
  eval_env: Any
  network: QNetwork
  optimizer: optax.GradientTransformation
  buffer: Any
  obs_shape: tuple[int, ...]
  obs_dtype: np.dtype
  num_actions: int
  replay_size: int
  episode_length: int
  start_iterations: int
  mesh: Any
  num_devices: int
  state_sharding: Any
  init: Callable
  run_chunk: Callable
  evaluate: Callable
  policy_q: Callable

  def env_steps(self, ts: TrainState) -> int:
    """Env steps so far (per seed), as a Python int (no int32 overflow)."""
    it = np.asarray(jax.device_get(ts.iteration)).reshape(-1)[0]
    return int(it) * self.config.num_envs


def make_train(env, config: DQNConfig, mesh=None, eval_env=None) -> Trainer:
  """Builds the jitted training functions for `env` (raw, unbatched, discrete).

  The env is wrapped here with `wrap_for_training(env, episode_length)`; pass it
  unwrapped.

  Args:
    env: brax-style env with `num_actions` (int) taking an int32 scalar action.
    config: `DQNConfig`.
    mesh: the devices to train on: a one-axis `jax.sharding.Mesh` with axis
      `distributed.AXIS` (default `distributed.make_mesh()`: every device).
    eval_env: the env `Trainer.evaluate` plays (raw, unwrapped; default `env`), e.g.
      the training env without its random starts, so that the best checkpoint is the
      best at the task evaluated later. Same observations and actions as `env`.
  Returns:
    `Trainer`.
  Raises:
    ConfigError: the env does not fit the config (no `num_actions`, already wrapped,
      no `info['duration']` for discount_mode='smdp', obs of another rank), an
      `eval_env` whose observations or actions differ from `env`'s, or
      num_envs / batch_size do not divide by the number of devices.
  """
  cfg = config
  if not isinstance(cfg, DQNConfig):
    raise ConfigError(f'config must be a DQNConfig, got {type(cfg).__name__}')
  num_actions = getattr(env, 'num_actions', None)
  if not isinstance(num_actions, (int, np.integer)) or num_actions < 1:
    raise ConfigError(f'the env must expose a positive int `num_actions` (discrete '
                      f'actions); got {num_actions!r}')
  num_actions = int(num_actions)
  raw_spec = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  if 'reset_step' in raw_spec.info:
    raise ConfigError('make_train wraps the env itself (wrap_for_training); pass the '
                      'unwrapped env')
  if cfg.discount_mode == 'smdp' and 'duration' not in raw_spec.info:
    raise ConfigError("discount_mode='smdp' needs an env that puts info['duration'] "
                      "(a meta-env); use discount_mode='step'")
  obs_shape = tuple(raw_spec.obs.shape)
  obs_dtype = np.dtype(raw_spec.obs.dtype)
  if cfg.augment_hflip and (len(cfg.augment_hflip) != num_actions or len(obs_shape) not in (2, 3)):
    raise ConfigError(
        f'augment_hflip mirrors images and maps each of the {num_actions} actions: it needs '
        f'{num_actions} entries (got {len(cfg.augment_hflip)}) and image obs (H, W[, C]) '
        f'(got obs of shape {obs_shape})')
  network = make_network(cfg, num_actions, len(obs_shape))
  episode_length = cfg.episode_length or int(getattr(env, 'episode_length', 0) or 0) \
      or DEFAULT_EPISODE_LENGTH
  train_env = wrap_for_training(env, episode_length)
  if eval_env is not None:
    eval_spec = jax.eval_shape(eval_env.reset, jax.random.PRNGKey(0))
    if (getattr(eval_env, 'num_actions', None) != num_actions
        or eval_spec.obs.shape != raw_spec.obs.shape or eval_spec.obs.dtype != raw_spec.obs.dtype):
      raise ConfigError(
          f'eval_env must match the training env: {num_actions} actions and obs '
          f'{raw_spec.obs.dtype}{tuple(raw_spec.obs.shape)}; it has '
          f'{getattr(eval_env, "num_actions", None)} and '
          f'{eval_spec.obs.dtype}{tuple(eval_spec.obs.shape)}')
  eval_env = EpisodeWrapper(env if eval_env is None else eval_env, episode_length, action_repeat=1)
  replay_size = cfg.resolved_replay_size()
  mesh = mesh if mesh is not None else distributed.make_mesh()
  if tuple(mesh.axis_names) != (AXIS,):
    raise ConfigError(f'the mesh must have the one axis {AXIS!r} '
                      f'(mjxnav.distributed.make_mesh), got axes {mesh.axis_names}')
  n_dev = distributed.shard_count(mesh)
  cfg.check_devices(n_dev)
  E, K, B, n = cfg.num_envs, cfg.updates_per_iteration, cfg.batch_size, cfg.n_step
  E_dev, B_dev = E // n_dev, B // n_dev
  # The per-device buffer: rows of E/n envs, the same replay_size // E steps each, so
  # the global buffer is the single-device layout split on the env axis.
  buffer = fbx.make_trajectory_buffer(
      add_batch_size=E_dev, sample_batch_size=B_dev, sample_sequence_length=n + 1,
      period=1, min_length_time_axis=n + 1, max_length_time_axis=replay_size // E)
  start_iterations = max(-(-cfg.burn_in // E), n + 1)
  optimizer = make_optimizer(cfg)
  apply = network.apply
  gamma = float(cfg.discount)

  def info_or_zero(state, k):
    return state.info[k] if k in state.info else jnp.zeros_like(state.reward)

  def make_item(obs, action, nxt):
    if cfg.discount_mode == 'smdp':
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

  # Everything below runs per device inside `shard_map` (see the module docstring):
  # arrays over envs hold this device's E/n rows, `shard` is its index d.
  def my_rows(x, shard):
    """Rows [d E/n, (d+1) E/n) of `x` (E, ...), drawn alike on every device."""
    if n_dev == 1:
      return x
    return jax.lax.dynamic_slice_in_dim(x, shard * E_dev, E_dev, axis=0)

  def init_one(key, shard):
    k_net, k_env, k_loop = jax.random.split(key, 3)
    dummy = jnp.zeros((1,) + obs_shape, obs_dtype)
    params = network.init(k_net, dummy)
    env_state = jax.vmap(train_env.reset)(my_rows(jax.random.split(k_env, E), shard))
    item = make_item(env_state.obs[0], jnp.zeros((), jnp.int32),
                     jax.tree.map(lambda x: x[0], env_state))
    buffer_state = buffer.init(item)
    zero = jnp.zeros((), jnp.int32)
    return TrainState(params=params, target_params=params,
                      opt_state=optimizer.init(params), buffer_state=buffer_state,
                      env_state=env_state, key=k_loop, iteration=zero, updates=zero,
                      last_sync=zero, fill=zero, episodes=zero)

  def q_values(params, obs):
    return apply(params, obs)

  # The learner's part of the state. Updates carry only this (never the buffer), so
  # neither the K-update scan nor the burn-in `cond` (a `select` under vmapped seeds)
  # ever copies the replay buffer.
  learner_fields = ('params', 'target_params', 'opt_state', 'updates', 'last_sync')
  psum = lambda x: jax.lax.psum(x, AXIS)

  def update(buffer_state, learner, key):
    # Each device samples B/n from its own rows; one device keeps the unsplit key.
    if n_dev > 1:
      key = jax.random.fold_in(key, jax.lax.axis_index(AXIS))
    if cfg.augment_hflip:  # (an extra split only when on: unchanged runs stay bit-identical)
      key, k_flip = jax.random.split(key)
    seq = buffer.sample(buffer_state, key).experience
    batch = make_transitions(seq, n)
    if cfg.augment_hflip:
      batch = hflip_augment(batch, k_flip, cfg.augment_hflip)
    batch = batch._replace(ret=batch.ret * cfg.reward_scale)
    # The gradient of this device's share of the global loss, then the sum over
    # devices: the gradient of the mean loss over all B samples, the same on every
    # device (so is the clipped Adam step, and the params stay replicated).
    (loss, aux), grads = jax.value_and_grad(dqn_loss, has_aux=True)(
        learner['params'], learner['target_params'], batch, apply, cfg.huber_delta, AXIS)
    grads, loss, aux = psum((grads, loss, aux))
    grad_norm = _tree_norm(grads)
    upd, opt_state = optimizer.update(grads, learner['opt_state'], learner['params'])
    params = optax.apply_updates(learner['params'], upd)
    updates = learner['updates'] + 1
    # Hard sync, counted in gradient updates (see the module docstring).
    sync = (updates - learner['last_sync']) >= cfg.target_update_period
    target_params = jax.tree.map(lambda p, t: jnp.where(sync, p, t), params,
                                 learner['target_params'])
    learner = {'params': params, 'target_params': target_params, 'opt_state': opt_state,
               'updates': updates,
               'last_sync': jnp.where(sync, updates, learner['last_sync'])}
    aux = {**aux, 'q_mean': aux['q_mean'] / cfg.reward_scale,   # in reward units
           'td_abs': aux['td_abs'] / cfg.reward_scale}
    return learner, {'loss': loss, 'grad_norm': grad_norm, **aux}

  metric_keys = ('loss', 'grad_norm', 'q_mean', 'td_abs', 'valid_frac')

  def learn(learner, buffer_state, key):
    learner, m = jax.lax.scan(lambda l, k: update(buffer_state, l, k), learner,
                              jax.random.split(key, K))
    return learner, jax.tree.map(jnp.mean, m)

  def no_learn(learner, buffer_state, key):
    return learner, {k: jnp.zeros((), jnp.float32) for k in metric_keys}

  def iteration(ts: TrainState, _):
    shard = jax.lax.axis_index(AXIS)
    key, k_explore, k_rand, k_learn = jax.random.split(ts.key, 4)
    env_state = ts.env_state
    obs = env_state.obs
    q = apply(ts.params, obs)
    eps = linear_epsilon(cfg, ts.iteration.astype(jnp.float32) * E)
    explore = my_rows(jax.random.uniform(k_explore, (E,)), shard) < eps
    rand = my_rows(jax.random.randint(k_rand, (E,), 0, num_actions, dtype=jnp.int32), shard)
    action = jnp.where(explore, rand, jnp.argmax(q, axis=-1).astype(jnp.int32))
    nxt = jax.vmap(train_env.step)(env_state, action)
    item = make_item(obs, action, nxt)
    buffer_state = buffer.add(ts.buffer_state, jax.tree.map(lambda x: x[:, None], item))
    ts = ts.replace(env_state=nxt, buffer_state=buffer_state, key=key,
                    iteration=ts.iteration + 1, fill=ts.fill + 1)
    learning = ts.fill >= start_iterations
    learner = {f: getattr(ts, f) for f in learner_fields}
    learner, lm = jax.lax.cond(learning, learn, no_learn, learner, buffer_state, k_learn)
    ts = ts.replace(**learner)
    done = nxt.done.astype(jnp.float32)
    em = nxt.info['episode_metrics']
    # Sums over all envs of all devices; means of equal-sized shards.
    stats = psum({
        'episodes': done.sum(),
        'return_sum': jnp.sum(done * em['sum_reward']),
        'length_sum': jnp.sum(done * em['length']),
        'success_sum': jnp.sum(done * info_or_zero(nxt, 'success')),
        'collision_sum': jnp.sum(done * info_or_zero(nxt, 'collision')),
        'faults': item['fault'].sum(),
    })
    stats.update({
        'learning': learning.astype(jnp.float32),
        'epsilon': eps,
        'q_acting': jax.lax.pmean(jnp.mean(jnp.where(jnp.isfinite(q), q, 0.0).max(-1)),
                                  AXIS) / cfg.reward_scale,
    })
    ts = ts.replace(episodes=ts.episodes + stats['episodes'].astype(jnp.int32))
    return ts, {**lm, **stats}

  def chunk_one(ts: TrainState):
    ts, m = jax.lax.scan(iteration, ts, None, length=cfg.iterations_per_chunk)
    nlearn = m['learning'].sum()
    eps_ = m['episodes'].sum()
    out = {k: jnp.sum(m[k] * m['learning']) / jnp.maximum(nlearn, 1.0)
           for k in metric_keys}
    safe = jnp.maximum(eps_, 1.0)
    nan = jnp.float32(jnp.nan)
    out.update({
        'episodes': eps_,
        'return_mean': jnp.where(eps_ > 0, m['return_sum'].sum() / safe, nan),
        'length_mean': jnp.where(eps_ > 0, m['length_sum'].sum() / safe, nan),
        'success_rate': jnp.where(eps_ > 0, m['success_sum'].sum() / safe, nan),
        'collision_rate': jnp.where(eps_ > 0, m['collision_sum'].sum() / safe, nan),
        'faults': m['faults'].sum(),
        'learning_frac': m['learning'].mean(),
        'epsilon': m['epsilon'][-1],
        'q_acting': m['q_acting'].mean(),
        'env_steps': ts.iteration.astype(jnp.float32) * E,
        'updates': ts.updates.astype(jnp.float32),
    })
    return ts, jax.tree.map(lambda x: x.astype(jnp.float32), out)

  evaluate_one = make_evaluate(eval_env, apply, episode_length, mesh)

  S = cfg.num_seeds
  if S == 1:
    init_fn = init_one
    chunk_fn = chunk_one
    eval_fn = evaluate_one
  else:
    init_fn = lambda key, shard: jax.vmap(lambda k: init_one(k, shard))(
        jax.random.split(key, S))
    chunk_fn = jax.vmap(chunk_one)
    eval_fn = lambda params, key, num_episodes: jax.vmap(
        lambda p: evaluate_one(p, key, num_episodes))(params)

  # The layout: env rows split over devices (axis 1 under a seed axis), rest replicated.
  abstract = jax.eval_shape(lambda k: init_fn(k, 0), jax.random.PRNGKey(0))
  lead = (None,) if S > 1 else ()

  def spec(path, _):
    names = [getattr(p, 'name', None) for p in path[:2]]
    rows = names[0] == 'env_state' or names == ['buffer_state', 'experience']
    return P(*lead, AXIS) if rows else P()

  specs = jax.tree_util.tree_map_with_path(spec, abstract)
  state_sharding = jax.tree.map(lambda p: NamedSharding(mesh, p), specs)
  init_sharded = distributed.shard_map(lambda k: init_fn(k, jax.lax.axis_index(AXIS)),
                                       mesh, in_specs=P(), out_specs=specs)
  chunk_sharded = distributed.shard_map(chunk_fn, mesh, in_specs=(specs,),
                                        out_specs=(specs, P()))

  return Trainer(
      config=cfg, env=env, train_env=train_env, eval_env=eval_env, network=network,
      optimizer=optimizer, buffer=buffer, obs_shape=obs_shape, obs_dtype=obs_dtype,
      num_actions=num_actions, replay_size=replay_size, episode_length=episode_length,
      start_iterations=start_iterations, mesh=mesh, num_devices=n_dev,
      state_sharding=state_sharding,
      init=jax.jit(init_sharded),
      run_chunk=jax.jit(chunk_sharded, donate_argnums=0),
      evaluate=jax.jit(eval_fn, static_argnums=2),
      policy_q=jax.jit(q_values))
