"""The env interface (`NavEnv`) and the shared machinery of mjxnav's MJX envs.

Every env follows brax's `Env` interface (`reset(rng) -> State`, `step(state, action)
-> State`) so that brax's wrappers and training agents run on it, and declares what
else it offers by the attributes of `NavEnv`. `State.info` always carries these keys
(scalars per env), which later stages rely on:

  xy        float32 (2,)  robot position in the world frame, metres
  progress  float32 ()    progress along the course centreline, 0 at start, 1 at goal
  region    int32 ()      region label at `xy` (course-specific; -1 outside the course)
  success   float32 ()    1.0 on the step that reached the goal
  collision float32 ()    1.0 on the step that collided (or fell, for legged robots)
  fault     float32 ()    1.0 on the step whose physics went non-finite or exploded
  rng       PRNG key      the env's own key stream

PRNG keys are raw `jax.random.PRNGKey` arrays (uint32[2]), as brax expects.
"""

from __future__ import annotations

import os
import re
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjxnav._mjx import mujoco, mjx  # before brax, which imports mjx loudly
from brax.envs import base as brax_base  # noqa: E402
from mjxnav.errors import ConfigError, ModelError

State = brax_base.State

# Matmul precision of the physics. On GPUs JAX's default is TF32-like (relative error
# ~3e-4); in the H100 run of 2026-12-13 (docs/RESULTS.md) 0.03-0.1% of Turtlebot steps
# blew up with it, never on the CPU. Networks keep the fast default.
PHYSICS_PRECISION = 'highest'

# A state whose joint speeds exceed this is treated as blown up even if still finite.
MAX_FINITE_QVEL = 1e3

INFO_KEYS = ('xy', 'progress', 'region', 'success', 'collision', 'fault')


def _geom_type(m: mujoco.MjModel, g: int) -> str:
  return mujoco.mjtGeom(int(m.geom_type[g])).name.removeprefix('mjGEOM_').lower()


def geom_label(m: mujoco.MjModel, g: int) -> str:
  name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
  return f'{name or f"geom {g}"} ({_geom_type(m, g)})'


def _one_line(e: BaseException) -> str:
  return ' '.join(str(e).split()).rstrip('.')


def put_model(m: mujoco.MjModel) -> mjx.Model:
  """`mjx.put_model` with errors that name the offending geoms.

  MJX raises a bare NotImplementedError for, e.g., cylinder-box contacts; we find the
  colliding geom pairs of those types so the user knows what to change.
  """
  try:
    return mjx.put_model(m)
  except (NotImplementedError, ValueError) as e:
    msg = _one_line(e)
    pairs = []
    named = {t.lower() for t in re.findall(r'mjGEOM_(\w+)', msg)}
    if 'collisions not implemented' in msg and named:
      for g1 in range(m.ngeom):
        for g2 in range(g1 + 1, m.ngeom):
          types = {_geom_type(m, g) for g in (g1, g2)}
          compatible = ((m.geom_contype[g1] & m.geom_conaffinity[g2]) or
                        (m.geom_contype[g2] & m.geom_conaffinity[g1]))
          b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
          if compatible and b1 != b2 and (b1 or b2) and types == named:
            pairs.append(f'{geom_label(m, g1)} with {geom_label(m, g2)}')
    hint = (f'; colliding geom pairs: {"; ".join(pairs[:5])}' if pairs else '')
    raise ModelError(
        f'MJX cannot simulate this model: {msg}{hint}. Use other primitives or set '
        'contype/conaffinity so these geoms do not collide.') from None


def load_model(path: str) -> mujoco.MjModel:
  """Loads an MJCF file with a one-line error naming the file and MuJoCo's complaint."""
  if not os.path.isfile(path):
    what = 'a directory, not a file' if os.path.isdir(path) else 'no such file'
    raise ModelError(f'cannot load MJCF {path}: {what}')
  try:
    return mujoco.MjModel.from_xml_path(str(path))
  except (ValueError, FileNotFoundError) as e:
    raise ModelError(f'cannot load MJCF {path}: {_one_line(e)}') from None


def first_fault(mx: mjx.Model, steps: int, ctrl=None) -> int | None:
  """Simulates `steps` physics steps from qpos0 holding `ctrl` (default zero) and
  returns the first step (1-based) whose state `physics_fault`s, or None."""
  data = mjx.make_data(mx)
  if ctrl is not None:
    data = data.replace(ctrl=jnp.asarray(ctrl, data.ctrl.dtype).reshape(data.ctrl.shape))

  def body(d, _):
    d = mjx.step(mx, d)
    return d, physics_fault(d)

  _, bad = jax.jit(lambda d: jax.lax.scan(body, d, None, length=steps))(data)
  bad = np.asarray(bad)
  return int(np.argmax(bad)) + 1 if bad.any() else None


def physics_fault(data: mjx.Data) -> jax.Array:
  """True where the physics state is non-finite or blew up (bool, per env)."""
  finite = jnp.isfinite(data.qpos).all() & jnp.isfinite(data.qvel).all()
  return ~finite | (jnp.abs(data.qvel) > MAX_FINITE_QVEL).any()


def sanitize(tree: Any, fault: jax.Array) -> Any:
  """Zeros every float leaf where `fault`, so no NaN leaks into buffers or losses."""
  def clean(x):
    if jnp.issubdtype(x.dtype, jnp.floating):
      return jnp.where(fault, jnp.zeros_like(x), jnp.nan_to_num(x))
    return x
  return jax.tree.map(clean, tree)


class NavEnv(brax_base.Env):
  """What the layers above an env (learners, the meta-env, baselines, evaluation) may
  read of it: brax's `Env` plus these, each with a default an env overrides where it
  has the capability.

  Attributes:
    num_actions: the number of discrete actions (int scalar actions), or None for a
      continuous action vector (the Q-learners need an int).
    episode_length: the default time limit in steps.
    course: a map of the course (`region_at`, `progress`, `draw`; the Turtlebot's
      `arena.Course`, the hexapod's), or None.
    meta_info_keys: `info` keys a meta-env copies out of each step (privileged inputs
      of hand-crafted switchers, e.g. turtlebot-dynamic's threat distance).
    layouts_as_data: `layout_arrays()` / `use_layout(arrays)` run other layouts of the
      course in one compilation (the Turtlebot envs, dynamic obstacles included).
    observes_lazily: `observation(state)` computes the observation of a state stepped
      without it (a meta-env whose policies ignore obs steps without the camera).
  """
  num_actions: int | None = None
  episode_length: int = 1000
  course: Any = None
  meta_info_keys: tuple[str, ...] = ()
  layouts_as_data: bool = False
  observes_lazily: bool = False

  def observation(self, state: State) -> jax.Array:
    """The observation of `state` (for envs with `observes_lazily`)."""
    raise NotImplementedError(f'{type(self).__name__} does not observe lazily')

  def draw_scene(self, ax, info: dict | None = None) -> None:
    """Draws what the course map lacks (e.g. moving obstacles at `info`'s positions)."""
    del ax, info


class MjxEnv(NavEnv):
  """An MJX physics env: model handling, substepping and fault detection.

  Subclasses implement `reset` and `step` in terms of `self.simulate`. The MuJoCo
  model and its MJX copy are static (closed over by jitted functions).
  """

  def __init__(self, mj_model: mujoco.MjModel, n_substeps: int):
    if n_substeps < 1:
      raise ConfigError(f'n_substeps must be >= 1, got {n_substeps}')
    self.mj_model = mj_model
    self.mjx_model = put_model(mj_model)
    self.n_substeps = int(n_substeps)

  @property
  def dt(self) -> float:
    """Control period in seconds (physics timestep x substeps)."""
    return float(self.mj_model.opt.timestep) * self.n_substeps

  @property
  def backend(self) -> str:
    return 'mjx'

  def make_data(self, qpos: jax.Array, qvel: jax.Array | None = None,
                mocap_pos: jax.Array | None = None) -> mjx.Data:
    """Fresh MJX data at `qpos` (and `qvel`), with kinematics computed."""
    data = mjx.make_data(self.mjx_model)
    data = data.replace(qpos=qpos.astype(data.qpos.dtype))
    if qvel is not None:
      data = data.replace(qvel=qvel.astype(data.qvel.dtype))
    if mocap_pos is not None:
      data = data.replace(mocap_pos=mocap_pos.astype(data.mocap_pos.dtype))
    with jax.default_matmul_precision(PHYSICS_PRECISION):
      return mjx.forward(self.mjx_model, data)

  def simulate(self, data: mjx.Data, ctrl: jax.Array, mocap_fn=None) -> mjx.Data:
    """Holds `ctrl` for `n_substeps` physics steps.

    `mocap_fn(data) -> mocap_pos`, if given, moves kinematic bodies before each
    substep (used for moving obstacles).
    """
    data = data.replace(ctrl=ctrl.astype(data.ctrl.dtype))

    def substep(d, _):
      if mocap_fn is not None:
        d = d.replace(mocap_pos=mocap_fn(d))
      return mjx.step(self.mjx_model, d), None

    with jax.default_matmul_precision(PHYSICS_PRECISION):
      data, _ = jax.lax.scan(substep, data, None, length=self.n_substeps)
    return data


def observation_spec(env) -> jax.ShapeDtypeStruct:
  """The abstract observation of `env.reset` (shape and dtype), traced once per env
  object: tracing a camera env's reset takes about a second, and loading, checking and
  wrapping policies ask for it many times. Kept in the object's own `__dict__`, so a
  wrapper (whose attribute lookups fall through to the env it wraps) traces its own."""
  spec = vars(env).get('_observation_spec') if hasattr(env, '__dict__') else None
  if spec is None:
    spec = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs
    try:
      object.__setattr__(env, '_observation_spec', spec)
    except (AttributeError, TypeError):  # an object without a __dict__: traced each time
      pass
  return spec


def stack_info(**values) -> dict[str, jax.Array]:
  """The standard info dict with dtypes fixed (so reset and step trace alike)."""
  out = {}
  for k, v in values.items():
    if k == 'region':
      out[k] = jnp.asarray(v, jnp.int32)
    elif k == 'rng':
      out[k] = v
    else:
      out[k] = jnp.asarray(v, jnp.float32)
  return out


def quat_yaw(q: jax.Array) -> jax.Array:
  """Yaw (rotation about world z) of a w-x-y-z quaternion."""
  w, x, y, z = q[0], q[1], q[2], q[3]
  return jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def yaw_quat(yaw) -> np.ndarray | jax.Array:
  """The w-x-y-z quaternion of a rotation by `yaw` about world z."""
  xp = jnp if isinstance(yaw, jax.Array) else np
  return xp.stack([xp.cos(yaw / 2), 0 * yaw, 0 * yaw, xp.sin(yaw / 2)])


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
  """Hamilton product of w-x-y-z quaternions (a then b, as mju_mulQuat)."""
  w1, x1, y1, z1 = a[0], a[1], a[2], a[3]
  w2, x2, y2, z2 = b[0], b[1], b[2], b[3]
  return jnp.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                    w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                    w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                    w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
