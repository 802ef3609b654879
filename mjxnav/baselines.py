"""Hand-crafted meta-policies and scripted behaviours: what the learned ones are
compared against. Envs expose the privileged information these read (region labels,
the course, obstacle threat distances) and never import them.

Selectors, (obs, info, key) -> int32 policy index:
  `constant_selector(i)`       one low-level policy alone;
  `region_selector(table)`     the paper's switcher: policy table[region] from the true
                               region label where the robot is;
  `lookahead_selector(env, table, d)`  the label of the path d metres further along it
                               (Turtlebot courses): it hands over before a new region;
  `sight_selector(env, table)` no label: the dark theme's policy while the bottom of
                               the camera frame shows the dark theme's colours;
  `threshold_selector(key, t, below, above)`  a switch on a privileged scalar of info
                               (turtlebot-dynamic: yield while a moving box threatens).
Scripted behaviours (`mjxnav.hier.LowLevelPolicy`) from the LIDAR: `DrivePolicy`,
`YieldPolicy` (turtlebot-dynamic's 'drive' and 'yield').

`named_policies(env)` are the behaviours an env's robot has by name (the hexapod's
gaits, the dynamic Turtlebot's scripted ones); `handcrafted_selectors(env, low, n)`
the hand-crafted rows of the evaluation table for an env.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav.envs import dynamic, hexapod, turtlebot
from mjxnav.errors import ConfigError
from mjxnav.hier import LowLevelPolicy, Selector
from mjxnav.renderer import lidar_angles

# Names of the hand-crafted rows of the evaluation table.
REGION = 'hand-crafted meta-policy'
AHEAD = 'hand-crafted, one meta-step look-ahead'
SIGHT = 'hand-crafted, by sight'


# ---------------------------------------------------------------------- selectors

def constant_selector(index: int) -> Selector:
  """Always policy `index`."""
  return lambda obs, info, key: jnp.int32(index)


def region_selector(table: Sequence[int]) -> Selector:
  """The hand-crafted meta-policy: policy `table[region]` from the true region label.

  Outside the course (region -1) it keeps table[0].
  """
  table = jnp.asarray(table, jnp.int32)
  return lambda obs, info, key: table[jnp.maximum(info['region'], 0)]


def threshold_selector(key: str, threshold: float, below: int, above: int) -> Selector:
  """A hand-crafted switch: policy `below` while the scalar `info[key]` < `threshold`,
  else policy `above` (e.g. yield while a moving obstacle is within `threshold` m)."""
  def select(obs, info, k):
    del obs, k
    return jnp.where(info[key] < threshold, below, above).astype(jnp.int32)
  return select


def lookahead_selector(env: turtlebot.TurtlebotEnv, table: Sequence[int],
                       distance: float) -> Selector:
  """Policy `table[region]` for the region of the course `distance` m further along
  the path than the robot (true labels, `Course.region_ahead`), so it hands over
  before a new region rather than inside it. The table uses one meta-step of driving
  forward (`TurtlebotEnv.meta_step_distance`). It reads `env.course` when it runs, so
  a layout swapped in (`TurtlebotEnv.use_layout`) is the one it looks along."""
  if not distance >= 0:
    raise ConfigError(f'the look-ahead distance must be >= 0 m, got {distance}')
  by_region = region_selector(table)

  def select(obs, info, key):
    ahead = env.course.region_ahead(info['progress'], distance)
    return by_region(obs, {**info, 'region': ahead}, key)
  return select


def dark_theme_share(frame: jax.Array, rows: int) -> jax.Array:
  """Share (float32 scalar) of the bottom `rows` rows of an RGB frame (uint8
  (H, W, 3)) in the dark theme's colours (`arena.THEMES[1]`): its purple floor
  ((110, 40, 150); lit, blue stays > 40 above green and above red) or its black walls
  (every channel < 40). The brick theme's grey floor and red-brown walls pass neither
  test: blue is their lowest channel, and their brightest channel stays >= 64 in the
  frames checked (tests/test_turtlebot.py: a share of exactly 0 deep in brick blocks)."""
  px = frame[-rows:, :, :3].astype(jnp.int32)
  r, g, b = px[..., 0], px[..., 1], px[..., 2]
  dark = ((b > g + 40) & (b > r)) | (jnp.max(px, axis=-1) < 40)
  return jnp.mean(dark.astype(jnp.float32))


def sight_selector(env: turtlebot.TurtlebotEnv, table: Sequence[int], threshold: float = 0.9,
                   rows: int | None = None) -> Selector:
  """Policy `table[1]` (the dark theme's) while more than `threshold` of the bottom
  `rows` rows of the camera frame (default the bottom sixth: the floor just ahead, or a
  wall the robot faces) show the dark theme's colours (`dark_theme_share`), else
  `table[0]`. It needs no region label; a boundary's hand-over comes when the robot
  sees the new theme under its nose."""
  c = env.config
  if c.obs != 'rgb':
    raise ConfigError(f"the sight switcher reads RGB frames; this env's obs is {c.obs!r}")
  if not 0.0 <= threshold < 1.0:
    raise ConfigError(f'the sight threshold is a share of pixels in [0, 1), got {threshold}')
  rows = max(1, c.height // 6) if rows is None else int(rows)
  if not 1 <= rows <= c.height:
    raise ConfigError(f'rows must be in 1..{c.height} (the frame height), got {rows}')
  brick_policy, dark_policy = (int(table[0]), int(table[1]))

  def select(obs, info, key):
    del info, key
    share = dark_theme_share(obs[..., -3:], rows)  # the newest frame of a stack
    return jnp.where(share > threshold, dark_policy, brick_policy).astype(jnp.int32)
  return select


def threat_selector(env: dynamic.DynamicEnv, low: Sequence[str]) -> Selector:
  """turtlebot-dynamic's switcher: yield while a threatening moving box is within
  `yield_distance` m (`info['threat_distance']`, privileged), else drive. `low`: the
  low-level policy specs, which must include 'drive' and 'yield'."""
  low = list(low)
  if 'drive' not in low or 'yield' not in low:
    raise ConfigError("the hand-crafted switcher of this env needs the low-level "
                      f"policies 'drive' and 'yield' (got {low})")
  return threshold_selector('threat_distance', env.config.yield_distance,
                            below=low.index('yield'), above=low.index('drive'))


def handcrafted_selectors(env, low: Sequence[str], n_steps: int,
                          table: Sequence[int] | None = None) -> dict[str, Selector]:
  """The hand-crafted rows of the evaluation table for `env` (in the table's order).

  turtlebot-dynamic: its threat switcher. Turtlebot courses: the region switcher, the
  one-meta-step look-ahead and (RGB) the sight switcher. Others with a course of
  regions (the hexapod): the region switcher. With fewer than two low-level policies
  there is nothing to switch between: none.
  """
  if len(low) < 2:
    return {}
  if isinstance(env, dynamic.DynamicEnv):
    return {REGION: threat_selector(env, low)}
  table = list(table or range(len(low)))
  out = {REGION: region_selector(table)}
  if isinstance(env, turtlebot.TurtlebotEnv):
    out[AHEAD] = lookahead_selector(env, table, env.meta_step_distance(n_steps))
    if env.config.obs == 'rgb':
      out[SIGHT] = sight_selector(env, table)
  return out


# ---------------------------------------------------------------------- behaviours

def named_policies(env) -> Mapping[str, LowLevelPolicy]:
  """The behaviours `env`'s robot has by name: the hexapod's CPG gaits ('fast',
  'high'), the dynamic Turtlebot's scripted 'drive' and 'yield'; {} for others."""
  if isinstance(env, hexapod.HexapodEnv):
    return {p.name: p for p in env.gait_policies()}
  if isinstance(env, dynamic.DynamicEnv):
    c = env.config
    common = dict(n_rays=c.lidar_rays, max_range=c.lidar_max_range,
                  turn_step=dynamic.TURN_EFFICIENCY * c.turn_rate * env.dt)
    return {'drive': DrivePolicy(**common), 'yield': YieldPolicy(**common)}
  return {}


def _wrap(a):
  return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def init_odometry(key=None) -> dict:
  """The scripted behaviours' shared state: dead-reckoned heading `yaw` (rad, 0 at the
  reset), the travel direction `ref` and drive's last chosen direction `aim` (rad, same
  frame), and yield's turn `dir` (0: not yielding, 1 left, 2 right). One structure for
  both, so the meta-env hands it over on a switch."""
  del key
  zero = jnp.zeros((), jnp.float32)
  return {'yaw': zero, 'ref': zero, 'aim': zero, 'dir': jnp.zeros((), jnp.int32)}


@dataclasses.dataclass(frozen=True)
class _Scripted:
  n_rays: int = 360
  max_range: float = 3.5
  turn_step: float = 0.234  # rad per turn action (see dynamic.TURN_EFFICIENCY)

  def init(self, key):
    return init_odometry(key)

  def _scan(self, obs):
    """The newest scan (n_rays,) of a stacked LIDAR observation, and its angles."""
    return obs[-self.n_rays:], jnp.asarray(lidar_angles(self.n_rays))

  def _turned(self, yaw, action):
    return yaw + jnp.where(action == turtlebot.LEFT, self.turn_step,
                           jnp.where(action == turtlebot.RIGHT, -self.turn_step, 0.0))



@dataclasses.dataclass(frozen=True)
class DrivePolicy(_Scripted):
  """Follow the corridor (and around static obstacles) from the LIDAR scan.

  For candidate directions within `window` of the travel direction `ref`, the
  clearance is how far a disc of radius `half_width` could go before touching a scan
  point; the score is min(clearance, `cap`) - `deviation_cost` * |angle from ref| -
  `stickiness` * |angle from the last chosen direction|: only near obstacles (within
  `cap`) steer it, and it does not dither between two near-equal ways (e.g. at
  corners). (A larger cap, or a bonus for long clear views, lines it up with the
  corridor sooner but makes it swerve after far moving boxes: fewer successes.) Turn toward the best direction, forward once within `tolerance`; driving forward pulls
  `ref` toward that direction by at most `ref_rate` per step (so the robot follows the
  corridor's turns, a swerve around an obstacle barely turns it, and after yielding it
  turns back to where it was going, not to the most open way back).
  """
  name: str = 'drive'
  window: float = math.radians(100)
  n_dirs: int = 41
  half_width: float = 0.2
  cap: float = 0.8
  deviation_cost: float = 0.15
  stickiness: float = 0.1
  tolerance: float = 0.15
  ref_rate: float = 0.25

  def act(self, pstate, obs, key):
    del key
    r, ang = self._scan(obs)
    px, py = r * jnp.cos(ang), r * jnp.sin(ang)
    ref_rel = _wrap(pstate['ref'] - pstate['yaw'])
    dev = jnp.linspace(-self.window, self.window, self.n_dirs)
    d = ref_rel + dev                                            # (D,) robot frame
    cd, sd = jnp.cos(d)[:, None], jnp.sin(d)[:, None]
    along = px[None] * cd + py[None] * sd                        # (D, R)
    perp = -px[None] * sd + py[None] * cd
    hit = (along > 0) & (jnp.abs(perp) < self.half_width)
    clear = jnp.min(jnp.where(hit, along, self.max_range), axis=1)
    aim_rel = _wrap(pstate['aim'] - pstate['yaw'])
    score = (jnp.minimum(clear, self.cap) - self.deviation_cost * jnp.abs(dev)
             - self.stickiness * jnp.abs(_wrap(d - aim_rel)))
    target = _wrap(d[jnp.argmax(score)])
    action = jnp.where(target > self.tolerance, turtlebot.LEFT,
                       jnp.where(target < -self.tolerance, turtlebot.RIGHT,
                                 turtlebot.FORWARD)).astype(jnp.int32)
    yaw = pstate['yaw']
    # Driving forward pulls the travel direction toward the way the robot goes, at most
    # `ref_rate` per step: corners turn it within a few steps, a swerve barely does.
    pull = jnp.clip(_wrap(yaw + target - pstate['ref']), -self.ref_rate, self.ref_rate)
    ref = jnp.where(action == turtlebot.FORWARD, pstate['ref'] + pull, pstate['ref'])
    return action, {'yaw': _wrap(self._turned(yaw, action)), 'ref': _wrap(ref),
                    'aim': _wrap(yaw + target), 'dir': jnp.zeros((), jnp.int32)}


@dataclasses.dataclass(frozen=True)
class YieldPolicy(_Scripted):
  """Wait for a gap: circle in place on turn arcs (there is no stop or reverse action).

  On activation it picks the side with more room (the nearer return within 45-135
  degrees either side: turn away from it) and keeps turning that way, so the robot
  loops on a circle of ~0.16 m diameter instead of zig-zagging forward; `ref` is kept,
  so `drive` resumes the old travel direction.
  """
  name: str = 'yield'

  def act(self, pstate, obs, key):
    del key
    r, ang = self._scan(obs)
    deg = np.degrees(lidar_angles(self.n_rays))
    left = jnp.asarray((deg >= 45) & (deg <= 135))
    right = jnp.asarray((deg >= 225) & (deg <= 315))
    room_left = jnp.min(jnp.where(left, r, self.max_range))
    room_right = jnp.min(jnp.where(right, r, self.max_range))
    fresh = jnp.where(room_left >= room_right, turtlebot.LEFT, turtlebot.RIGHT)
    action = jnp.where(pstate['dir'] > 0, pstate['dir'], fresh).astype(jnp.int32)
    return action, {'yaw': _wrap(self._turned(pstate['yaw'], action)), 'ref': pstate['ref'],
                    'aim': pstate['aim'], 'dir': action}
