"""`make_train`: the learner that `DQNConfig.algorithm` names, built for an env."""

from __future__ import annotations

from mjxnav.dqn import double_dqn, pqn
from mjxnav.dqn.config import DQNConfig
from mjxnav.dqn.trainer import Trainer, setup

LEARNERS = {'dqn': double_dqn.make, 'pqn': pqn.make}


def make_train(env, config: DQNConfig, mesh=None, eval_env=None) -> Trainer:
  """Builds the jitted training functions for `env` (raw, unbatched, discrete).

  The env is wrapped here with `wrap_for_training(env, episode_length)`; pass it
  unwrapped.

  Args:
    env: brax-style env with `num_actions` (int) taking an int32 scalar action.
    config: `DQNConfig` (its `algorithm` picks the learner).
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
      `eval_env` whose observations or actions differ from `env`'s, or per-device
      shares (num_envs, batch_size, PQN minibatches) that do not divide.
  """
  s = setup(env, config, mesh, eval_env)
  return LEARNERS[s.config.algorithm](s)
