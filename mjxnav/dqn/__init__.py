"""Q-learning for thousands of envs at once, everything on the device.

Two learners, one interface, chosen by `DQNConfig.algorithm`:
  'dqn'  the paper's double dueling DQN with an on-device replay buffer and a target
         network (`double_dqn`): an iteration is vmapped epsilon-greedy acting over
         num_envs -> env.step -> replay add -> K gradient updates (after burn-in) ->
         hard target sync when due;
  'pqn'  parallel Q-learning (`pqn`): an iteration is a rollout of `rollout_steps`
         steps of every env -> Q(lambda) targets in one reverse scan -> `epochs` x
         `minibatches` gradient steps; no replay, no target network, LayerNorm.
They serve the Turtlebot behaviours (from pixels) and the meta-policy alike (the
meta-env is just another discrete-action env). `make_train(env, config)` returns a
`Trainer` whose jitted `run_chunk(ts)` runs `iterations_per_chunk` iterations as one
`lax.scan`, with the `TrainState` buffers donated: no host round-trip per step. The
host loop (logging, evaluation, checkpoints) is `train` (`runner`); checkpoints and
loading policies are `checkpoint`.

Modules: `config` (DQNConfig), `network` (Q-network, optimizer, exploration),
`targets` (TD targets and losses, pure functions), `replay` (trajectory items, the
buffer), `evaluate` (greedy evaluation), `trainer` (what both learners share),
`double_dqn`, `pqn`, `train` (make_train), `checkpoint`, `runner`, `policy` (the
greedy policy of a trained network).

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
  world's (`targets.hflip_augment`). For worlds that are mirror-symmetric; the paper has none.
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
bit for bit). `num_envs` and the DQN `batch_size` must divide by n (ConfigError).

## Parallel Q-learning (PQN)
Gallici et al. (2024), "Simplifying Deep Temporal Difference Learning": with many
parallel envs, a rollout of T steps of every env is as decorrelated as replay, and
LayerNorm in the network makes bootstrapping from the online network stable, so neither
a buffer nor a target network is needed. Targets are Q(lambda) returns,
G_t = r_t + gamma_t [(1 - lambda) max_a Q(o_{t+1}, a) + lambda G_{t+1}], cut where the
episode ended (termination: no bootstrap; truncation: from the last frame alone), where
the next transition is masked (a reset step or a fault) and at the rollout's end
(`targets.rollout_targets`); SMDP discounts apply as for DQN. The rollout's Q-values
come from acting, so the only extra forward pass is at its last observation.
"""

from mjxnav.dqn.checkpoint import check_compatible, load_policy
from mjxnav.dqn.config import DEFAULT_EPISODE_LENGTH, RESUMABLE_FIELDS, DQNConfig
from mjxnav.dqn.evaluate import make_evaluate
from mjxnav.dqn.network import QNetwork, linear_epsilon, make_network, make_optimizer
from mjxnav.dqn.policy import GreedyPolicy, evaluate_policy, greedy_policy
from mjxnav.dqn.runner import TrainResult, read_metrics, train
from mjxnav.dqn.targets import (Transitions, double_q_select, dqn_loss, hflip_augment,
                                lambda_returns, make_transitions, nstep_window, q_loss,
                                rollout_targets)
from mjxnav.dqn.train import make_train
from mjxnav.dqn.trainer import TrainState, Trainer

__all__ = [
    'DQNConfig', 'RESUMABLE_FIELDS', 'DEFAULT_EPISODE_LENGTH', 'QNetwork', 'make_network',
    'make_optimizer', 'linear_epsilon', 'make_evaluate', 'TrainState', 'Trainer', 'make_train',
    'double_q_select', 'nstep_window', 'make_transitions', 'Transitions', 'hflip_augment',
    'dqn_loss', 'lambda_returns', 'rollout_targets', 'q_loss', 'train', 'TrainResult',
    'read_metrics', 'load_policy', 'check_compatible', 'GreedyPolicy', 'greedy_policy',
    'evaluate_policy',
]
