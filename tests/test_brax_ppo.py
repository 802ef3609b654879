"""brax's PPO trains on an mjxnav env through brax's Env interface, unchanged.

Its own file so that a parallel test run (pytest-xdist, `--dist loadfile`) can give this
long test a worker of its own, beside the other hexapod tests.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjxnav


def _device_put_replicated(x, devices):
  """jax.device_put_replicated, removed in jax 0.10 but still called by brax 0.14's PPO."""
  mesh = jax.sharding.Mesh(np.array(devices), ('d',))
  sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec('d'))
  return jax.tree.map(
      lambda a: jax.device_put(jnp.broadcast_to(jnp.asarray(a)[None],
                                                (len(devices),) + jnp.shape(a)), sharding), x)


@pytest.mark.slow
def test_brax_ppo_learns_to_walk_forward_on_flat(monkeypatch):
  """A CPU-sized PPO run (tiny nets, 8 envs, 2 s episodes): the eval return goes up."""
  import functools  # pylint: disable=import-outside-toplevel
  from brax.training.agents.ppo import networks as ppo_networks  # pylint: disable=import-outside-toplevel
  from brax.training.agents.ppo import train as ppo  # pylint: disable=import-outside-toplevel
  if not hasattr(jax, 'device_put_replicated'):
    monkeypatch.setattr(jax, 'device_put_replicated', _device_put_replicated, raising=False)
  env = mjxnav.make('hexapod-flat', obs='proprio')
  returns = []
  network = functools.partial(ppo_networks.make_ppo_networks,
                              policy_hidden_layer_sizes=(32, 32),
                              value_hidden_layer_sizes=(32, 32))
  ppo.train(env, num_timesteps=20_000, episode_length=100, num_envs=8, batch_size=8,
            num_minibatches=4, unroll_length=10, num_updates_per_batch=4,
            learning_rate=1e-3, entropy_cost=1e-3, discounting=0.97,
            normalize_observations=True, num_evals=2, num_eval_envs=8,
            deterministic_eval=True, network_factory=network, seed=0,
            progress_fn=lambda step, m: returns.append(float(m['eval/episode_reward'])))
  assert len(returns) == 2 and np.isfinite(returns).all()
  # Deterministic evals (8 episodes of 2 s) before and after training: the initial
  # policy about stands still; PPO finds forward motion (return is 100 per metre).
  assert returns[-1] > returns[0] + 5.0, returns
