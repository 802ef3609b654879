"""The reproduction's protocol and settings, fixed in one place.

Layouts (course seeds) come in three disjoint sets, chosen once and kept fixed:
  TRAIN_SEEDS    the pools policies train on (a layout drawn per episode);
  VAL_SEEDS      the periodic evaluations during training, which keep the best
                 checkpoint (from the course's start);
  HELDOUT_SEEDS  the reported tables only: no policy trains or selects on them.
Every run records its pool in its checkpoints (env_kwargs) and the reproduction writes
the three sets into its `protocol.json`.
"""

from __future__ import annotations

import dataclasses

from mjxnav.config import Validated, field
from mjxnav.dqn import DQNConfig
from mjxnav.errors import ConfigError

TRAIN_SEEDS = tuple(range(1000, 1064))
VAL_SEEDS = tuple(range(900, 908))
HELDOUT_SEEDS = tuple(range(0, 24))
# The training stages whose policies a meta-policy can sequence.
META_LOW_STAGES = ('pi1', 'pi2', 'single')

# The learners' low-level settings on one GPU (pixels, 64x48 RGB, thousands of envs).
LOW_LEVEL = {
    # The paper's DQN as tuned for the GPU (3-step targets, rewards x 0.01 in the TD
    # targets, target synced every 2,000 updates).
    'dqn': DQNConfig(
        algorithm='dqn', num_envs=2048, batch_size=512, updates_per_iteration=4, n_step=3,
        target_update_period=2000, learning_rate=1e-4, reward_scale=0.01,
        replay_size=1_000_000, burn_in=50_000, epsilon_decay_steps=2_000_000,
        iterations_per_chunk=250, eval_every=4_000_000, eval_episodes=512,
        checkpoint_every=10_000_000, keep_checkpoints=1),
    # PQN: 8,192 envs x 8-step rollouts, 2 passes of 8 minibatches of 8,192 samples.
    'pqn': DQNConfig(
        algorithm='pqn', num_envs=8192, rollout_steps=8, epochs=2, minibatches=8,
        td_lambda=0.65, learning_rate=2.5e-4, max_grad_norm=10.0, reward_scale=0.01,
        epsilon_end=0.01, epsilon_decay_steps=10_000_000, iterations_per_chunk=25,
        eval_every=15_000_000, eval_episodes=512, checkpoint_every=50_000_000,
        keep_checkpoints=1),
}


@dataclasses.dataclass(frozen=True)
class Preset(Validated):
  """A reproduction: courses, layout sets, learners and budgets.

  Attributes:
    pi1_env, pi2_env: where the elementary policies train (every layout of the compound
      course in one theme: both layout kinds in their own look).
    compound_env: the compound course (the single policy and the meta-policy).
    elementary_envs: pi1's and pi2's own elementary courses, for their held-out tables.
    train_seeds, val_seeds, heldout_seeds: the three disjoint sets of layouts.
    low, meta: the learners of the low-level policies and of the meta-policy.
    low_steps, meta_steps: their budgets (env steps; meta-steps).
    meta_low: the stages whose policies the meta-policy sequences (meta action i runs
      the i-th): the paper's pair ('pi1', 'pi2'), or with 'single' as a third behaviour.
    n_steps: N, of training and of the headline row; sweep_n: the N sweep beside it.
    env_kwargs: the camera (and other env options) of every env.
    episodes: per held-out layout and row; n_sweep_episodes: per layout at each N;
      layout_batch: held-out layouts evaluated at once (batches of layout_batch x episodes).
    stage_minutes: each training stage's time budget (None: its step budget alone).
  """
  name: str
  pi1_env: str
  pi2_env: str
  compound_env: str
  elementary_envs: tuple[str, ...]
  train_seeds: tuple[int, ...] = field(TRAIN_SEEDS, ge=0, min_len=1)
  val_seeds: tuple[int, ...] = field(VAL_SEEDS, ge=0, min_len=1)
  heldout_seeds: tuple[int, ...] = field(HELDOUT_SEEDS, ge=0, min_len=1)
  low: DQNConfig = LOW_LEVEL['pqn']
  meta: DQNConfig = DQNConfig(discount_mode='smdp')
  low_steps: int = field(50_000_000, ge=1)
  meta_steps: int = field(5_000_000, ge=1)
  meta_low: tuple[str, ...] = field(('pi1', 'pi2'), choices=META_LOW_STAGES, min_len=2)
  n_steps: int = field(2, ge=1)
  sweep_n: tuple[int, ...] = field((1, 2, 5, 10), ge=1)
  env_kwargs: tuple[tuple[str, object], ...] = ()
  episodes: int = field(1000, ge=1)
  n_sweep_episodes: int = field(256, ge=1)
  layout_batch: int = field(8, ge=1)
  stage_minutes: float | None = field(None, gt=0.0)

  def _check(self):
    if len(set(self.meta_low)) != len(self.meta_low):
      raise ConfigError(f'Preset.meta_low names a stage twice: {self.meta_low!r}')
    sets = {'train': set(self.train_seeds), 'val': set(self.val_seeds),
            'heldout': set(self.heldout_seeds)}
    for a, b in (('train', 'val'), ('train', 'heldout'), ('val', 'heldout')):
      both = sets[a] & sets[b]
      if both:
        raise ConfigError(f'the {a} and {b} layouts must be disjoint; both hold {sorted(both)}')

  def protocol(self) -> dict:
    """What the run's protocol.json records."""
    return {'preset': self.name, 'train_seeds': list(self.train_seeds),
            'val_seeds': list(self.val_seeds), 'heldout_seeds': list(self.heldout_seeds),
            'n_steps': self.n_steps, 'meta_low': list(self.meta_low),
            'low_learner': self.low.algorithm, 'meta_learner': self.meta.algorithm}


def _gpu_meta(low: DQNConfig) -> DQNConfig:
  """The meta-level settings of a low-level learner on the GPU: SMDP discounting, fewer
  envs (a meta-step is N env steps), faster exploration decay, frequent evaluations."""
  meta = dataclasses.replace(low, discount_mode='smdp', epsilon_decay_steps=1_000_000,
                             eval_every=2_000_000, eval_episodes=512)
  if low.algorithm == 'pqn':
    return dataclasses.replace(meta, num_envs=4096, iterations_per_chunk=10)
  return dataclasses.replace(meta, burn_in=20_000)


PRESETS = {
    'gpu': Preset(
        name='gpu', pi1_env='turtlebot-compound-brick', pi2_env='turtlebot-compound-dark',
        compound_env='turtlebot-compound', elementary_envs=('turtlebot-env1', 'turtlebot-env2'),
        low=LOW_LEVEL['pqn'], meta=_gpu_meta(LOW_LEVEL['pqn']),
        low_steps=50_000_000, meta_steps=8_000_000, meta_low=('pi1', 'pi2', 'single'),
        n_steps=2, stage_minutes=2.2),
    # Minutes on 2 CPU cores: the whole pipeline on the short compound course, at 32x24
    # (the tests; it learns little).
    'tiny': Preset(
        name='tiny', pi1_env='turtlebot-tiny-compound-brick', pi2_env='turtlebot-tiny-compound-dark',
        compound_env='turtlebot-tiny-compound',
        elementary_envs=('turtlebot-tiny-compound-brick', 'turtlebot-tiny-compound-dark'),
        train_seeds=(100, 101, 102), val_seeds=(200,), heldout_seeds=(0, 1),
        low=DQNConfig(algorithm='pqn', num_envs=16, rollout_steps=4, epochs=1, minibatches=2,
                      iterations_per_chunk=8, conv_features=(8, 16, 16), hidden=32,
                      learning_rate=1e-3, max_grad_norm=10.0, reward_scale=0.01,
                      epsilon_decay_steps=2048, eval_every=10**6, eval_episodes=8,
                      checkpoint_every=512, keep_checkpoints=2, save_replay=True),
        meta=DQNConfig(algorithm='pqn', num_envs=16, rollout_steps=4, epochs=1, minibatches=2,
                       iterations_per_chunk=4, conv_features=(8, 16, 16), hidden=32,
                       learning_rate=1e-3, max_grad_norm=10.0, reward_scale=0.01,
                       discount_mode='smdp', epsilon_decay_steps=512, eval_every=10**6,
                       eval_episodes=8, checkpoint_every=256, keep_checkpoints=2,
                       save_replay=True),
        low_steps=4096, meta_steps=1024, meta_low=('pi1', 'pi2', 'single'), n_steps=2,
        sweep_n=(1, 2),
        env_kwargs=(('width', 32), ('height', 24)), episodes=8, n_sweep_episodes=4,
        layout_batch=2),
}


# The learner each preset offers beside its default (`with_learner`), for comparisons.
_TINY_DQN = DQNConfig(algorithm='dqn', num_envs=16, batch_size=32, updates_per_iteration=1,
                      n_step=3, target_update_period=64, replay_size=4096, burn_in=256,
                      iterations_per_chunk=32, conv_features=(8, 16, 16), hidden=32,
                      learning_rate=1e-3, reward_scale=0.01, epsilon_decay_steps=2048,
                      eval_every=10**6, eval_episodes=8, checkpoint_every=512,
                      keep_checkpoints=2, save_replay=True)
_LEARNERS = {
    'gpu': {'dqn': (LOW_LEVEL['dqn'], _gpu_meta(LOW_LEVEL['dqn']))},
    'tiny': {'dqn': (_TINY_DQN, dataclasses.replace(
        _TINY_DQN, discount_mode='smdp', epsilon_decay_steps=512, checkpoint_every=256))},
}


def with_learner(preset: Preset, learner: str) -> Preset:
  """`preset` with `learner` ('dqn' or 'pqn') training every stage, at that learner's
  settings for the preset's scale (`LOW_LEVEL` on the GPU)."""
  if learner == preset.low.algorithm:
    return preset
  offered = _LEARNERS.get(preset.name, {})
  if learner not in offered:
    raise ConfigError(f'the {preset.name} preset has no {learner!r} settings; it offers '
                      f'{", ".join(sorted({preset.low.algorithm, *offered}))}')
  low, meta = offered[learner]
  return dataclasses.replace(preset, low=low, meta=meta)
