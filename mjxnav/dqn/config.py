"""`DQNConfig`: the hyper-parameters of both learners (see the package docstring).

Every field declares beside it what it allows (`mjxnav.config.field`), and a config is
checked once, when it is made: a bad value is a one-line `ConfigError`.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax

from mjxnav.config import Validated, field
from mjxnav.errors import ConfigError

DEFAULT_EPISODE_LENGTH = 1000


@dataclasses.dataclass(frozen=True)
class DQNConfig(Validated):
  """Hyper-parameters of `make_train` (paper defaults where the paper gives one).

  `algorithm` picks the learner: 'dqn', the paper's double dueling DQN with replay
  and a target network; or 'pqn', parallel Q-learning (Gallici et al. 2024): no
  replay, no target network, LayerNorm in the torso, Q(lambda) targets over rollouts
  of `rollout_steps` steps of every env. Fields marked (DQN) or (PQN) apply to that
  learner only.

  Schedules (`total_steps`, `burn_in`, `epsilon_decay_steps`, `eval_every`,
  `checkpoint_every`) count env steps summed over envs (per seed); the target period
  counts gradient updates.
  """
  algorithm: Literal['dqn', 'pqn'] = 'dqn'
  # Schedule (env steps).
  total_steps: int = field(10_000_000, ge=1)
  num_envs: int = field(1024, ge=1)
  # DQN: env steps of every env per chunk; PQN: rollouts (of rollout_steps) per chunk.
  iterations_per_chunk: int = field(100, ge=1)
  episode_length: int | None = field(None, ge=1)  # None: the env's, else 1000
  # An episode that starts in a chunk starts from a fresh reset drawn at the chunk's
  # start (a new start cell, a new layout of a pool); False: every env restarts from
  # its first reset's state, as brax's AutoResetWrapper does.
  fresh_starts: bool = True
  # Replay (DQN).
  replay_size: int | None = field(None, ge=1)  # None: 1,000,000 on an accelerator, 100,000 on CPU
  burn_in: int = field(50_000, ge=0)
  batch_size: int = field(512, ge=1)
  updates_per_iteration: int = field(8, ge=1)
  n_step: int = field(1, ge=1)
  target_update_period: int = field(2_000, ge=1)  # gradient updates between hard syncs
  # Rollouts (PQN).
  rollout_steps: int = field(16, ge=1)   # T: steps of every env per update
  td_lambda: float = field(0.65, ge=0.0, le=1.0)
  epochs: int = field(2, ge=1)            # passes over each rollout
  minibatches: int = field(4, ge=1)       # gradient steps per pass
  # Learning.
  learning_rate: float = field(2.5e-4, gt=0.0)
  # 'linear': the rate falls linearly to 0 over `total_updates` (PQN's schedule; it
  # settles the policy late in a run). Its length is fixed when training starts: a run
  # resumed with another total_steps decays over the new length from where it is.
  lr_decay: Literal['none', 'linear'] = 'none'
  adam_eps: float = field(1e-8, gt=0.0)
  max_grad_norm: float = field(1.0, gt=0.0)
  huber_delta: float = field(1.0, gt=0.0)
  reward_scale: float = field(1.0, gt=0.0)   # rewards x this in TD targets (Q in scaled units)
  discount: float = field(0.99, ge=0.0, le=1.0)
  discount_mode: Literal['step', 'smdp'] = 'step'
  # Mirror augmentation of image obs: () = off; else action k becomes
  # augment_hflip[k] in a left-right mirrored world (see `targets.hflip_augment`).
  augment_hflip: tuple[int, ...] = field((), ge=0)
  # Exploration.
  epsilon_start: float = field(1.0, ge=0.0, le=1.0)
  epsilon_end: float = field(0.05, ge=0.0, le=1.0)
  epsilon_decay_steps: int = field(1_000_000, ge=0)
  # Network.
  conv_features: tuple[int, ...] = field((32, 64, 64), ge=1, min_len=1)
  conv_kernels: tuple[int, ...] = field((8, 4, 3), ge=1, min_len=1)
  conv_strides: tuple[int, ...] = field((4, 2, 1), ge=1, min_len=1)
  mlp_features: tuple[int, ...] = field((256, 256), ge=1)
  hidden: int = field(512, ge=1)
  dueling: bool = True
  layer_norm: bool | None = None  # LayerNorm after each torso layer; None: on for PQN only
  # 'bfloat16': conv/dense math in bf16 (params, optimizer state and Q stay float32).
  compute_dtype: Literal['float32', 'bfloat16'] = 'float32'
  # Runs (`mjxnav.dqn.train`; `make_train` itself takes its key from `Trainer.init`).
  seed: int = field(0, ge=0)
  num_seeds: int = field(1, ge=1)
  eval_every: int = field(500_000, ge=1)
  # 0: no evaluations (no best checkpoint: the last one is the run's result), for
  # runs evaluated elsewhere (the demo's table).
  eval_episodes: int = field(256, ge=0)
  # What makes an evaluation the best so far (checkpoints/best): 'success' ranks by
  # success rate, then mean return; 'return' by mean return, then success rate.
  best_by: Literal['success', 'return'] = 'success'
  checkpoint_every: int = field(1_000_000, ge=1)
  keep_checkpoints: int = field(3, ge=1)
  save_replay: bool = False  # DQN: the replay and env states go into `last` checkpoints

  def _check(self) -> None:
    def need(ok, msg):
      if not ok:
        raise ConfigError(msg)

    if self.replay_size is not None:
      self.check_replay(self.replay_size)
    n = len(self.conv_features)
    need(len(self.conv_kernels) == n and len(self.conv_strides) == n,
         'conv_features, conv_kernels and conv_strides must be of equal length, got '
         f'{self.conv_features}, {self.conv_kernels}, {self.conv_strides}')
    need(sorted(self.augment_hflip) == list(range(len(self.augment_hflip))),
         'augment_hflip must be empty or a permutation of 0..num_actions-1 (the action '
         f'each action becomes in the mirrored world), got {self.augment_hflip}')
    if self.algorithm == 'pqn':
      need(self.rollout_samples % self.minibatches == 0,
           f'num_envs x rollout_steps ({self.rollout_samples}) must be divisible by '
           f'minibatches ({self.minibatches}): each gradient step takes an equal share')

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
    """Raises ConfigError unless the per-device shares divide evenly: num_envs (each
    device steps num_envs / n envs) and the DQN batch or the PQN minibatch."""
    n = int(num_devices)
    checks = [('num_envs', self.num_envs, 'steps')]
    if self.algorithm == 'dqn':
      checks.append(('batch_size', self.batch_size, 'samples'))
    for name, v, what in checks:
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
  def use_layer_norm(self) -> bool:
    return self.algorithm == 'pqn' if self.layer_norm is None else bool(self.layer_norm)

  @property
  def rollout_samples(self) -> int:
    """PQN: transitions in one rollout (num_envs x rollout_steps)."""
    return self.num_envs * self.rollout_steps

  @property
  def steps_per_iteration(self) -> int:
    """Env steps (summed over envs) of one iteration: a step of every env (DQN) or a
    rollout of every env (PQN)."""
    return self.num_envs * (self.rollout_steps if self.algorithm == 'pqn' else 1)

  @property
  def total_updates(self) -> int:
    """Gradient steps of a whole run (per seed): PQN's epochs x minibatches per rollout;
    DQN's K per env step of every env after the burn-in."""
    iterations = -(-self.total_steps // self.steps_per_iteration)
    if self.algorithm == 'pqn':
      return max(1, iterations * self.epochs * self.minibatches)
    learning = -(-max(self.total_steps - self.burn_in, 0) // self.num_envs)
    return max(1, learning * self.updates_per_iteration)

  @property
  def steps_per_chunk(self) -> int:
    return self.steps_per_iteration * self.iterations_per_chunk

  @property
  def replay_ratio(self) -> float:
    """Sampled transitions per env step: K * B / num_envs (DQN), epochs (PQN)."""
    if self.algorithm == 'pqn':
      return float(self.epochs)
    return self.updates_per_iteration * self.batch_size / self.num_envs


# Config fields that may differ when a run is resumed (they do not change what was
# computed so far, nor any array shape).
RESUMABLE_FIELDS = ('total_steps', 'eval_every', 'eval_episodes', 'checkpoint_every',
                    'keep_checkpoints', 'save_replay')
