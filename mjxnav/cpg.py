"""Central pattern generators (CPG) for the hexapod's two gaits.

One phase oscillator per leg, coupled into a tripod (in the spirit of Sartoretti et al.,
"Central pattern generator with inertial feedback for stable locomotion and climbing in
unstructured terrain", ICRA 2018, whose coupled oscillators lock the legs of a tripod in
phase and the two tripods in anti-phase):

    dphi_i/dt = 2 pi f + w sum_j K_ij sin(phi_j - phi_i)

with K_ij = +1 for two legs of the same tripod and -1 for legs of different tripods,
which makes the tripod pattern (legs 1-3-5 at phi, legs 2-4-6 at phi + pi) the stable
locked state, where the coupling term vanishes and every leg runs at exactly `f`.

Each phase is warped by the duty factor (stance occupies the fraction `duty` of a cycle,
the phase psi runs 0 -> pi in stance and pi -> 2 pi in swing) and mapped to the leg's
three joint targets (sign conventions in `mjxnav/models/hexapod.xml`):

    coxa  = stride * cos(psi)                      forward at touch-down, back at lift-off
    femur = stance_femur + step_height * lift      lift = max(0, -sin psi), swing only
    tibia = stance_tibia + tibia_lift * step_height * lift

A gait starts from the standing pose (stride and step height filtered up from 0), so
the first targets match the robot's rest pose. Gait switching: both gaits share one
`CpgState`. The phases carry over unchanged, and
the gait's shape (frequency, stride, step height, duty, offsets) is itself part of the
state, low-pass filtered toward the active gait's values with time constant
`transition_time`. The joint targets are continuous functions of (phase, shape), so
switching gaits never makes them jump.

Gait order (as everywhere in mjxnav): gait 0 = `fast` (low steps, quick) = pi1, gait 1 =
`high` (high steps, slow) = pi2.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjxnav.errors import ConfigError

NUM_LEGS = 6
NUM_JOINTS = 18  # coxa, femur, tibia per leg; leg-major, as the model's actuators

# Tripod membership of legs 1..6 (index 0..5): legs 1, 3, 5 are tripod A (0), legs
# 2, 4, 6 tripod B (1).
TRIPOD = np.array([0, 1, 0, 1, 0, 1], np.int32)

# K_ij: +1 same tripod, -1 other tripod, 0 on the diagonal.
COUPLING_MATRIX = np.where(TRIPOD[:, None] == TRIPOD[None, :], 1.0, -1.0).astype(np.float32)
np.fill_diagonal(COUPLING_MATRIX, 0.0)

# The locked tripod pattern: phase offsets of legs 1..6.
TRIPOD_PHASES = (np.pi * TRIPOD).astype(np.float32)

# Control period of the hexapod env (s): 4 physics steps of 5 ms.
CONTROL_DT = 0.02

# Order of the filtered shape vector in `CpgState.shape`.
SHAPE_FIELDS = ('frequency', 'stride', 'step_height', 'duty', 'tibia_lift',
                'stance_femur', 'stance_tibia')


@dataclasses.dataclass(frozen=True)
class GaitParams:
  """Shape of one CPG gait.

  Attributes:
    frequency: stepping frequency in Hz (cycles of each leg per second).
    stride: coxa swing amplitude in rad (the foot sweeps +-stride about rest).
    step_height: femur lift at mid-swing in rad (sets the foot clearance).
    duty: fraction of a cycle each foot is on the ground, in [0.5, 0.9) (a tripod
      needs >= 0.5 to keep three feet down).
    tibia_lift: tibia motion per femur lift in swing (>0 swings the foot outward and
      further up, <0 folds it in).
    stance_femur: femur angle in stance, rad (trims body height).
    stance_tibia: tibia angle in stance, rad (>0 spreads the feet).
    coupling: oscillator coupling strength w in rad/s per link.
    transition_time: time constant in s of the shape filter that blends gaits on a
      switch.
  """

  frequency: float
  stride: float
  step_height: float
  duty: float = 0.5
  tibia_lift: float = 0.0
  stance_femur: float = 0.0
  stance_tibia: float = 0.0
  coupling: float = 2.0
  transition_time: float = 0.25

  def __post_init__(self):
    def check(ok, msg):
      if not ok:
        raise ConfigError(f'GaitParams: {msg}')
    check(self.frequency > 0, f'frequency must be > 0 Hz, got {self.frequency}')
    check(0 < self.stride <= 0.8, f'stride must be in (0, 0.8] rad, got {self.stride}')
    check(0 <= self.step_height <= 1.3,
          f'step_height must be in [0, 1.3] rad, got {self.step_height}')
    check(0.5 <= self.duty < 0.9, f'duty must be in [0.5, 0.9), got {self.duty}')
    check(self.coupling >= 0, f'coupling must be >= 0, got {self.coupling}')
    check(self.transition_time > 0,
          f'transition_time must be > 0 s, got {self.transition_time}')

  def shape(self) -> np.ndarray:
    """The filtered part of the gait, float32 (len(SHAPE_FIELDS),)."""
    return np.array([getattr(self, k) for k in SHAPE_FIELDS], np.float32)


# gait 0: low quick steps (flat ground); gait 1: high slow steps (obstacles).
FAST = GaitParams(frequency=2.0, stride=0.35, step_height=0.3, duty=0.5, tibia_lift=0.0)
HIGH = GaitParams(frequency=1.0, stride=0.35, step_height=1.0, duty=0.6, tibia_lift=0.3)


@struct.dataclass
class CpgState:
  """Oscillator state, shared by all gaits (so it carries over on a switch).

  Attributes:
    phase: float32 (6,), each leg's oscillator phase in [0, 2 pi).
    shape: float32 (len(SHAPE_FIELDS),), the current (filtered) gait shape.
  """

  phase: jax.Array
  shape: jax.Array


def init_state(params: GaitParams, phase: Any = None, standing: bool = True) -> CpgState:
  """A CPG state at `phase` (default: the locked tripod).

  Args:
    params: the gait to start in.
    phase: float (6,) initial phases, or None for the locked tripod pattern.
    standing: start from the standing pose (stride and step height 0, so the joint
      targets start at the robot's rest pose and the gait ramps up over
      ~`transition_time`), instead of mid-gait (`params`' shape).
  """
  if phase is None:
    phase = TRIPOD_PHASES
  shape = params.shape()
  if standing:
    shape[[SHAPE_FIELDS.index('stride'), SHAPE_FIELDS.index('step_height')]] = 0.0
  return CpgState(phase=jnp.asarray(phase, jnp.float32) % (2 * jnp.pi),
                  shape=jnp.asarray(shape))


def warp_phase(phase: jax.Array, duty: jax.Array) -> jax.Array:
  """Maps oscillator phase to gait phase psi: stance [0, pi), swing [pi, 2 pi).

  Args:
    phase: float32 (...), in [0, 2 pi).
    duty: float32 (...) or scalar, stance fraction.

  Returns:
    float32 (...), psi; stance covers `duty` of the phase, swing the rest.
  """
  split = 2 * jnp.pi * duty
  stance = phase / (2 * duty)
  swing = jnp.pi + (phase - split) / (2 * (1 - duty))
  return jnp.where(phase < split, stance, swing)


def joint_targets(state: CpgState) -> jax.Array:
  """The 18 joint targets of a CPG state, float32 (18,), leg-major (coxa, femur, tibia)."""
  s = dict(zip(SHAPE_FIELDS, state.shape))
  psi = warp_phase(state.phase, s['duty'])
  lift = jnp.maximum(0.0, -jnp.sin(psi))
  coxa = s['stride'] * jnp.cos(psi)
  femur = s['stance_femur'] + s['step_height'] * lift
  tibia = s['stance_tibia'] + s['tibia_lift'] * s['step_height'] * lift
  return jnp.stack([coxa, femur, tibia], axis=-1).reshape(NUM_JOINTS).astype(jnp.float32)


def step_state(state: CpgState, params: GaitParams, dt: float) -> CpgState:
  """Integrates the oscillators and the shape filter over one control period `dt`.

  The phases advance at the (filtered) frequency plus the tripod coupling (explicit
  Euler at the control rate); the shape relaxes toward `params` exactly (first order,
  time constant `params.transition_time`).
  """
  freq = state.shape[SHAPE_FIELDS.index('frequency')]
  k = jnp.asarray(COUPLING_MATRIX)
  diff = state.phase[None, :] - state.phase[:, None]  # [i, j] = phi_j - phi_i
  dphi = 2 * jnp.pi * freq + params.coupling * jnp.sum(k * jnp.sin(diff), axis=1)
  phase = (state.phase + dt * dphi) % (2 * jnp.pi)
  alpha = 1.0 - math.exp(-dt / params.transition_time)
  shape = state.shape + alpha * (jnp.asarray(params.shape()) - state.shape)
  return CpgState(phase=phase.astype(jnp.float32), shape=shape.astype(jnp.float32))


@dataclasses.dataclass(frozen=True)
class GaitPolicy:
  """A CPG gait as a `mjxnav.hier.LowLevelPolicy` (ignores observations).

  `act` advances the oscillators by one control period and returns the joint targets
  (float32 (18,)) for the env to hold over that period.

  Attributes:
    name: 'fast' or 'high' (or a custom name).
    params: the gait's shape.
    dt: control period in s (the env's `dt`).
  """

  name: str
  params: GaitParams
  dt: float = CONTROL_DT
  uses_obs: ClassVar[bool] = False  # open loop: a MetaEnv need not render every step

  def init(self, key: jax.Array) -> CpgState:
    del key  # Deterministic: locked tripod, ramping up from the standing pose.
    return init_state(self.params)

  def act(self, pstate: CpgState, obs: Any, key: jax.Array) -> tuple[jax.Array, CpgState]:
    del obs, key
    pstate = step_state(pstate, self.params, self.dt)
    return joint_targets(pstate), pstate


def gait_policies(dt: float = CONTROL_DT) -> tuple[GaitPolicy, GaitPolicy]:
  """The two gaits as low-level policies, in mjxnav's gait order: `(fast, high)`."""
  if dt <= 0:
    raise ConfigError(f'dt must be > 0 s, got {dt}')
  return GaitPolicy('fast', FAST, dt), GaitPolicy('high', HIGH, dt)


def switch_act(policies, index: jax.Array, pstate: CpgState, obs: Any, key: jax.Array):
  """`policies[index].act(pstate, obs, key)` for a traced gait `index` (int32 ()).

  The gaits share one state, so all are evaluated (six oscillators: cheap) and the
  chosen one's (action, state) is picked.
  """
  outs = [p.act(pstate, obs, key) for p in policies]
  return jax.tree.map(lambda *xs: jnp.stack(xs)[index], *outs)


def schedule_targets(policies, gait: jax.Array, state: CpgState | None = None):
  """Runs the CPG over a gait schedule (a helper for open-loop rollouts and tests).

  Args:
    policies: sequence of `GaitPolicy` sharing one dt.
    gait: int32 (T,), the index into `policies` active at each control step.
    state: initial `CpgState` (default: `policies[0]`'s initial state).

  Returns:
    (targets float32 (T, 18), final CpgState).
  """
  if state is None:
    state = policies[0].init(jax.random.PRNGKey(0))
  key = jax.random.PRNGKey(0)

  def body(s, g):
    a, s = switch_act(policies, g, s, None, key)
    return s, a

  state, targets = jax.lax.scan(body, state, jnp.asarray(gait, jnp.int32))
  return targets, state
