"""The Turtlebot env against C MuJoCo, kinematics by hand, and the course geometry."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjxnav
from mjxnav import arena, baselines, evaluation, hier
from mjxnav._mjx import mujoco, mjx
from mjxnav.envs import turtlebot, wrappers
from mjxnav.envs.base import quat_mul, quat_yaw, yaw_quat
from mjxnav.errors import ConfigError, UnknownNameError


# `tiny` (the tiny course, LIDAR obs, jitted reset/step) is in conftest.py.


def _drive(env, step, state, action, n):
  for _ in range(n):
    state = step(state, jnp.int32(action))
  return state


def test_mjx_matches_c_mujoco(tiny):
  env, reset, step = tiny
  m = env.mj_model
  d = mujoco.MjData(m)
  state = reset(jax.random.PRNGKey(0))
  d.qpos[:] = np.asarray(state.pipeline_state.qpos)
  mujoco.mj_forward(m, d)
  dx = state.pipeline_state
  mstep = jax.jit(lambda dx, u: mjx.step(env.mjx_model, dx.replace(ctrl=u)))
  rng = np.random.default_rng(0)
  for i in range(50):
    u = env._wheels[int(rng.integers(3))]
    d.ctrl[:] = np.asarray(u)
    mujoco.mj_step(m, d)
    dx = mstep(dx, u)
  # float32 vs float64 and a 6-iteration solver: compare the planar state tightly;
  # pitch/roll rates are contact chatter of a few 0.01 rad/s and are left out.
  np.testing.assert_allclose(np.asarray(dx.qpos), d.qpos, atol=5e-3)
  planar = [0, 1, 5, 6, 7]  # vx, vy, yaw rate, wheel speeds
  np.testing.assert_allclose(np.asarray(dx.qvel)[planar], d.qvel[planar], atol=3e-2)


def test_forward_speed_and_turn_rates(tiny):
  env, reset, step = tiny
  c = env.config
  s0 = _drive(env, step, reset(jax.random.PRNGKey(1)), turtlebot.FORWARD, 3)  # spin up
  s1 = _drive(env, step, s0, turtlebot.FORWARD, 10)
  dist = float(jnp.linalg.norm(s1.info['xy'] - s0.info['xy']))
  expected = c.forward_speed * 10 * env.dt  # wheel radius x commanded wheel speed
  assert dist == pytest.approx(expected, rel=0.08)
  for action, sign in ((turtlebot.LEFT, 1), (turtlebot.RIGHT, -1)):
    a = _drive(env, step, s0, action, 2)
    b = _drive(env, step, a, action, 4)
    dyaw = float(quat_yaw(b.pipeline_state.qpos[3:7]) - quat_yaw(a.pipeline_state.qpos[3:7]))
    assert dyaw * sign > 0
    assert abs(dyaw) / (4 * env.dt) == pytest.approx(c.turn_rate, rel=0.15)
    # An arc forward, not a spin in place: the base moves at about turn_speed.
    moved = float(jnp.linalg.norm(b.info['xy'] - a.info['xy']))
    assert moved / (4 * env.dt) == pytest.approx(c.turn_speed, rel=0.25)


def test_a_new_course_needs_an_episode_length(monkeypatch):
  """A course added to arena.COURSES (ARCHITECTURE.md's recipe) without a default
  episode length is a config error naming the fix, not a KeyError."""
  monkeypatch.setitem(arena.COURSES, 'mine', arena.COURSES['tiny'])
  with pytest.raises(ConfigError, match="course 'mine' has no default episode length"):
    turtlebot.TurtlebotConfig(course='mine').validate()
  assert turtlebot.TurtlebotConfig(course='mine', episode_length=50).validate()


def test_the_wheel_limit_is_the_models(tiny):
  """Config validation refuses wheel speeds the actuators would clamp; its limit must
  be the model's ctrlrange."""
  env = tiny[0]
  np.testing.assert_array_equal(env.mj_model.actuator_ctrlrange,
                                [[-turtlebot.WHEEL_CTRL_LIMIT, turtlebot.WHEEL_CTRL_LIMIT]] * 2)
  assert np.abs(np.asarray(env._wheels)).max() < turtlebot.WHEEL_CTRL_LIMIT


def test_driving_into_a_wall_collides(tiny):
  env, reset, step = tiny
  state = reset(jax.random.PRNGKey(0))
  # Face the side wall (+90 degrees) and drive forward.
  qpos = state.pipeline_state.qpos.at[3:7].set(jnp.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]))
  state = state.replace(pipeline_state=jax.jit(env.make_data)(qpos))
  rewards = []
  for _ in range(20):
    state = step(state, jnp.int32(turtlebot.FORWARD))
    rewards.append(float(state.reward))
    if state.done:
      break
  assert state.done == 1 and state.info['collision'] == 1 and state.info['success'] == 0
  assert rewards[-1] == -200.0 and all(r == 5.0 for r in rewards[:-1])
  # The side wall's surface is 0.23 m from the centreline: it collided near there.
  assert float(state.info['min_range']) < env.config.collision_distance
  assert 0.06 < float(state.info['xy'][1]) < 0.23


@pytest.mark.parametrize('name', ['turtlebot-env1', 'turtlebot-env2'])
def test_scripted_follower_reaches_goal(name):
  env = mjxnav.make(name, obs='lidar')

  def rollout(key):
    def body(s, _):
      s2 = env.step(s, env.scripted_action(s))
      return jax.tree.map(lambda a, b: jnp.where(s.done > 0, a, b), s, s2), (s2.done, s2.info['success'], s2.info['progress'])
    _, out = jax.lax.scan(body, env.reset(key), None, length=env.episode_length)
    return out

  done, success, progress = jax.jit(jax.vmap(rollout))(jax.random.split(jax.random.PRNGKey(0), 4))
  assert np.all(np.asarray(done).max(1) == 1)
  assert np.all(np.asarray(success).max(1) == 1)
  p = np.asarray(progress)
  assert np.all(np.diff(p, axis=1) >= -0.01)  # monotone up to start jitter
  assert np.all(p[:, -1] == 1.0)


@pytest.fixture(scope='session')
def tiny_random():
  env = mjxnav.make('turtlebot-tiny', obs='lidar', random_start_fraction=1.0)
  return env, jax.jit(env.reset), jax.jit(env.step)


def test_vmap_jit_independent_envs(tiny_random):
  env, reset, step1 = tiny_random
  keys = jax.random.split(jax.random.PRNGKey(3), 8)
  states = jax.jit(jax.vmap(env.reset))(keys)
  xy = np.asarray(states.info['xy'])
  assert len({tuple(np.round(p, 4)) for p in xy}) == 8  # different keys, different starts
  step = jax.jit(jax.vmap(env.step))
  actions = jnp.array([0, 1, 2, 0, 1, 2, 0, 0], jnp.int32)
  for _ in range(5):
    states = step(states, actions)
  leaves = jax.tree.leaves(states)
  assert all(np.all(np.isfinite(np.asarray(x))) for x in leaves if jnp.issubdtype(x.dtype, jnp.floating))
  # Env independence: env 0 batched equals env 0 alone.
  s = reset(keys[0])
  for _ in range(5):
    s = step1(s, actions[0])
  np.testing.assert_allclose(np.asarray(states.info['xy'][0]), np.asarray(s.info['xy']), atol=1e-3)


def test_reset_and_step_trace_alike(tiny):
  env, reset, step = tiny
  s0 = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  s1 = jax.eval_shape(env.step, s0, jnp.int32(0))
  assert jax.tree.structure(s0) == jax.tree.structure(s1)
  for a, b in zip(jax.tree.leaves(s0), jax.tree.leaves(s1)):
    assert a.shape == b.shape and a.dtype == b.dtype


def test_course_queries_by_hand():
  course = arena.make_course('tiny')  # six cells in a straight line along +x
  cs = course.spec.cell_size
  assert course.length == pytest.approx(4.5 * cs)
  xs = jnp.array([[0.0, 0.0], [cs, 0.05], [2.2 * cs, -0.1], [4.6 * cs, 0.0], [5 * cs, 0.0]])
  np.testing.assert_allclose(np.asarray(course.progress(xs)),
                             [0.0, 1 / 4.5, 2.2 / 4.5, 1.0, 1.0], atol=1e-6)
  assert np.asarray(course.progress(jnp.array([9.0, 9.0]))) == 0.0
  assert int(course.region_at(jnp.array([9.0, 9.0]))) == -1
  comp = arena.make_course('compound')
  assert comp.switches >= 2
  np.testing.assert_array_equal(np.asarray(comp.region_at(jnp.asarray(comp.centres))), comp.regions)


def test_lookahead_switcher_hands_over_one_meta_step_before_the_region():
  # tiny-compound: cells 0-3 brick (region 0), 4-7 dark (1), 8-11 brick; cell k's
  # centre lies k cells along the path, the first boundary 3.5 cells along it.
  env = mjxnav.make('turtlebot-tiny-compound', obs='lidar', lidar_rays=8).unwrapped
  course = env.course
  cs = course.spec.cell_size
  assert list(course.regions) == [0] * 4 + [1] * 4 + [0] * 4
  d = env.meta_step_distance(10)
  assert d == pytest.approx(10 * 0.25 * 0.2)  # 10 steps of 0.2 s at 0.25 m/s
  assert d == pytest.approx(cs)
  select = baselines.lookahead_selector(env, [0, 1], d)
  at = lambda cells: int(select(None, {'progress': jnp.float32(cells * cs / course.length)}, None))
  # Looking one cell ahead, it picks pi2 from 2.5 cells along the path (the boundary
  # at 3.5 minus one cell) and pi1 again from 6.5.
  assert [at(2.4), at(2.6), at(3.0), at(6.4), at(6.6), at(7.4)] == [0, 1, 1, 1, 0, 0]
  # Without look-ahead it hands over at the boundaries themselves (3.5 and 7.5 cells).
  same = baselines.lookahead_selector(env, [0, 1], 0.0)
  at0 = lambda cells: int(same(None, {'progress': jnp.float32(cells * cs / course.length)}, None))
  assert [at0(0.0), at0(3.4), at0(3.6), at0(7.4), at0(7.6), at0(10.0)] == [0, 0, 1, 1, 0, 0]
  with pytest.raises(ConfigError, match='look-ahead'):
    baselines.lookahead_selector(env, [0, 1], -0.1)


def test_dark_theme_share_by_hand():
  frame = np.zeros((6, 4, 3), np.uint8)
  frame[:] = arena.THEMES[0].floor_rgb                 # grey brick-theme floor
  frame[0, :] = (156, 74, 47)                          # red-brown brick, top row
  frame[-2:, :2] = arena.THEMES[1].floor_rgb           # purple: 4 of the bottom 8 pixels
  frame[-1, 3] = (10, 10, 12)                          # a black wall pixel: 5 of 8
  share = lambda rows: float(baselines.dark_theme_share(jnp.asarray(frame), rows))
  assert share(2) == 5 / 8
  assert share(6) == pytest.approx(5 / 24)
  assert share(1) == 3 / 4
  frame[:] = (156, 74, 47)
  assert share(6) == 0.0


def test_sight_switcher_picks_the_theme_it_sees():
  # tiny-compound (cells 0-3 brick, 4-7 dark, 8-11 brick), from its RGB camera, the
  # robot on the centreline facing along it: deep in a block the bottom of the frame
  # is that block's floor (or wall), so the switcher picks that block's policy.
  env = mjxnav.make('turtlebot-tiny-compound', width=32, height=24).unwrapped
  course = env.course
  cs = course.spec.cell_size
  select = baselines.sight_selector(env, [0, 1])

  def look(s):  # the frame from the centreline point s metres along, facing along it
    p, q = course.centreline_point(s), course.centreline_point(s + 0.05)
    yaw = jnp.arctan2(q[1] - p[1], q[0] - p[0])
    qpos = env._qpos0.at[:2].set(p).at[3:7].set(quat_mul(yaw_quat(yaw), env._quat0))
    obs = env._frame(env.make_data(qpos))
    return select(obs, {}, None), baselines.dark_theme_share(obs, 4)

  cells = np.array([1.0, 2.0, 5.0, 6.0, 9.0])
  picks, shares = jax.jit(jax.vmap(look))(jnp.asarray(cells * cs))
  picks, shares = picks.tolist(), np.asarray(shares)
  assert np.asarray(course.region_at(course.centreline_point(jnp.asarray(cells * cs)))).tolist() == picks
  assert picks == [0, 0, 1, 1, 0]
  np.testing.assert_array_equal(shares, [0, 0, 1, 1, 0])  # no pixel of the other theme
  with pytest.raises(ConfigError, match='share of pixels'):
    baselines.sight_selector(env, [0, 1], threshold=1.0)
  with pytest.raises(ConfigError, match='RGB'):
    baselines.sight_selector(mjxnav.make('turtlebot-tiny-compound', obs='lidar', lidar_rays=8).unwrapped, [0, 1])


def test_blocks_reached_along_the_course_by_hand():
  from mjxnav import evaluation, hier
  course = arena.make_course('tiny-compound')  # cells 0-3 brick, 4-7 dark, 8-11 brick
  cs = course.spec.cell_size
  want = [(0.0, 3.5 * cs, 0), (3.5 * cs, 7.5 * cs, 1), (7.5 * cs, 10.5 * cs, 0)]
  np.testing.assert_allclose(course.region_spans(), want)
  # Five episodes ending 0.5, 3.6, 7.4 and 8 cells along the path, and one at the goal.
  arc = np.array([0.5, 3.6, 7.4, 8.0, 10.5]) * cs
  success = np.array([0, 0, 0, 0, 1.0])
  e = len(arc)
  r = evaluation.EvalResult('x', np.zeros(e), success, np.zeros(e), 1 - success, np.zeros((e, 2)),
                      arc / course.length, np.zeros(e, np.int32), np.zeros((1, 1, 2)),
                      np.zeros((1, 1)), np.zeros((1, 1)))
  reached = evaluation.reached_blocks({'x': r}, course)
  assert reached == {'x': {'dark 1': 0.8, 'brick 2': 0.4, 'goal': 0.2}}
  assert '| x | 80.0 | 40.0 | 20.0 |' in evaluation.format_reached(reached)


def _inside_walls(walls, step=0.02):
  """Which points of a grid over the course lie inside a wall box (bool)."""
  lo, hi = (walls[:, :2] - walls[:, 3:5]).min(0), (walls[:, :2] + walls[:, 3:5]).max(0)
  x, y = np.meshgrid(np.arange(lo[0], hi[0], step) + step / 2, np.arange(lo[1], hi[1], step) + step / 2)
  xy = np.stack([x.ravel(), y.ravel()], 1)
  return (np.abs(xy[:, None, :] - walls[None, :, :2]) <= walls[None, :, 3:5]).all(-1).any(-1)


def test_painting_a_course_in_one_theme_keeps_its_layout():
  """Themes do not enter the layout's random walk (the one-theme courses that pi1 and
  pi2 train on rely on it): the same cells, and walls covering the same ground, merged
  into fewer boxes."""
  ref = arena.Course(arena.COURSES['compound'], 0)
  for theme, name in enumerate(('compound-brick', 'compound-dark')):
    course = arena.Course(arena.COURSES[name], 0)
    np.testing.assert_array_equal(course.cells, ref.cells)
    assert set(course.regions) == {theme} and set(course.wall_regions) == {theme}
    assert len(course.walls) < len(ref.walls)
    assert np.array_equal(_inside_walls(course.walls), _inside_walls(ref.walls))


def _turn_patterns(course, k=4):
  """The distinct sequences of k consecutive turns along a course's path (-1 right,
  0 straight on, +1 left, from the cross product of successive cell steps)."""
  d = np.diff(course.cells, axis=0)
  turns = np.sign(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0])
  return {tuple(turns[i:i + k]) for i in range(len(turns) - k + 1)}


def test_long_training_course_holds_more_of_the_compound_turn_patterns():
  # Why env2-long exists: pi2 trained on env2 meets turn sequences on the compound
  # course that env2 never shows it (docs/RESULTS.md).
  short, long_ = _turn_patterns(arena.make_course('env2')), _turn_patterns(arena.make_course('env2-long'))
  compound = _turn_patterns(arena.make_course('compound'))
  assert len(long_) >= 2 * len(short)
  assert len(compound & long_) >= 2 * len(compound & short)
  long_course = arena.make_course('env2-long')
  assert long_course.n == 48 and set(long_course.regions) == {1}


def test_wall_distance_matches_brute_force():
  course = arena.make_course('env2', 1)
  rng = np.random.default_rng(0)
  pts = course.centres[rng.integers(course.n, size=80)] + rng.uniform(-0.25, 0.25, (80, 2))
  w = course.walls
  inside = np.any(np.all(np.abs(pts[:, None] - w[None, :, :2]) < w[None, :, 3:5], -1), -1)
  pts = pts[~inside][:50]  # (inside a wall the distance is negative, by design)
  # Brute force: densely sample each wall's boundary.
  best = np.full(len(pts), np.inf)
  for cx, cy, _, hx, hy, _ in course.walls:
    t = np.linspace(-1, 1, 2001)
    edge = np.concatenate([np.stack([cx + hx * t, cy + hy * np.ones_like(t)], 1),
                           np.stack([cx + hx * t, cy - hy * np.ones_like(t)], 1),
                           np.stack([cx + hx * np.ones_like(t), cy + hy * t], 1),
                           np.stack([cx - hx * np.ones_like(t), cy + hy * t], 1)])
    best = np.minimum(best, np.linalg.norm(pts[:, None] - edge[None], axis=-1).min(1))
  got = np.asarray(jax.vmap(course.wall_distance)(jnp.asarray(pts)))
  np.testing.assert_allclose(got, best, atol=1e-3)


def test_episode_wrappers_truncate_and_reset_next_step(tiny):
  env = tiny[0]
  wenv = wrappers.wrap_for_training(env, 5)
  reset, step = jax.jit(wenv.reset), jax.jit(wenv.step)
  s = reset(jax.random.PRNGKey(0))
  first_xy = np.asarray(s.info['xy'])
  for i in range(5):
    s = step(s, jnp.int32(0))
  assert s.done == 1 and s.info['truncation'] == 1 and s.info['reset_step'] == 0
  s = step(s, jnp.int32(0))  # the reset step
  assert s.done == 0 and s.info['reset_step'] == 1 and s.reward == 0
  np.testing.assert_allclose(np.asarray(s.info['xy']), first_xy)
  # Reaching the goal ends the episode but bootstraps (truncation), a collision does not.
  genv = wrappers.wrap_for_training(env, 200)
  s = jax.jit(genv.reset)(jax.random.PRNGKey(0))
  gstep = jax.jit(genv.step)
  for _ in range(80):
    s = gstep(s, jnp.int32(0))
    if s.done:
      break
  assert s.info['success'] == 1 and s.info['truncation'] == 1


def test_bad_input_errors(tiny):
  env, reset, _ = tiny
  with pytest.raises(UnknownNameError, match='turtlebot-env1'):
    mjxnav.make('turtlebot-nope')
  with pytest.raises(ConfigError, match='valid'):
    mjxnav.make('turtlebot-tiny', colour='red')
  with pytest.raises(ConfigError):
    mjxnav.make('turtlebot-tiny', obs='sonar')
  with pytest.raises(ConfigError, match='forward arcs'):
    mjxnav.make('turtlebot-tiny', turn_rate=5.0)
  state = reset(jax.random.PRNGKey(0))  # jitted: an eager MJX reset takes a minute
  with pytest.raises(ConfigError, match='action'):
    env.step(state, 3)


def test_camera_sees_each_theme():
  """The camera's bottom rows show the floor of the region the robot stands in, and
  'gray' is the luminance of 'rgb'."""
  env = mjxnav.make('turtlebot-tiny-compound', start_jitter_xy=0.0, start_jitter_yaw=0.0)
  course = env.course
  make = jax.jit(env.make_data)
  render = jax.jit(lambda d: env.renderer.render(d)[0])
  qpos0 = np.asarray(env._qpos0)
  for region in (0, 1):
    k = int(np.nonzero(course.regions == region)[0][1])
    xy, yaw = course.start_pose(k)
    qpos = qpos0.copy()
    qpos[:2] = xy
    qpos[3:7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
    rgb = np.asarray(render(make(jnp.asarray(qpos, jnp.float32))), np.float32)
    floor = rgb[-3:, 24:40].reshape(-1, 3).mean(0)
    want = np.array(arena.THEMES[region].floor_rgb, np.float32)
    # Lit floor: the theme's colour up to brightness (same hue: compare directions).
    cos = floor @ want / (np.linalg.norm(floor) * np.linalg.norm(want))
    assert cos > 0.99, (region, floor, want)
  genv = mjxnav.make('turtlebot-tiny', obs='gray')
  cenv = mjxnav.make('turtlebot-tiny', obs='rgb')
  g = np.asarray(jax.jit(genv.reset)(jax.random.PRNGKey(0)).obs, np.float32)[..., 0]
  c = np.asarray(jax.jit(cenv.reset)(jax.random.PRNGKey(0)).obs, np.float32)
  np.testing.assert_allclose(g, c @ np.array([0.299, 0.587, 0.114]), atol=0.51)


def test_a_padded_course_answers_as_its_unpadded_self():
  """A layout at a pad (a bigger grid, stand-in walls) is the same course: its jnp
  queries agree exactly with the unpadded layout's everywhere on its grid, its floor
  texture holds the unpadded one's texels at the same rows and columns, and a pad
  too small for the layout is refused."""
  seeds = [0, 1, 2, 3]
  pad = arena.common_padding('tiny-compound', seeds)
  rng = np.random.default_rng(0)
  shapes = set()
  for seed in seeds:
    plain = arena.make_course('tiny-compound', seed)
    padded = arena.make_course('tiny-compound', seed, pad)
    shapes.add(tuple((k, v.shape) for k, v in padded.arrays.items()))
    assert len(padded.model_walls) == pad.n_walls
    lo = padded.grid_origin * 0.5 - 0.25
    xy = jnp.asarray(lo + rng.random((2000, 2)) * np.array(pad.grid_shape) * 0.5, jnp.float32)
    for query in ('cell_index', 'region_at', 'progress'):
      np.testing.assert_array_equal(getattr(padded, query)(xy), getattr(plain, query)(xy), query)
    # Wall distance from the path (where the robot can be): the stand-ins are farther.
    on_path = jnp.asarray(plain.centres + rng.uniform(-0.2, 0.2, plain.centres.shape), jnp.float32)
    np.testing.assert_array_equal(jax.vmap(padded.wall_distance)(on_path),
                                  jax.vmap(plain.wall_distance)(on_path))
    floors = []
    for course in (plain, padded):
      spec = mujoco.MjSpec()
      course.add_to_spec(spec)
      m = spec.compile()
      t = m.texture('course_floor')
      floors.append(m.tex_data[t.adr[0]:t.adr[0] + t.height[0] * t.width[0] * 3]
                    .reshape(t.height[0], t.width[0], 3))
    h, w = floors[0].shape[:2]
    np.testing.assert_array_equal(floors[1][:h, :w], floors[0])  # grown at +x and -y
    assert np.all(floors[1][h:] == 150) and np.all(floors[1][:, w:] == 150)
  assert len(shapes) == 1  # every layout's arrays stack
  small = arena.LayoutPadding((pad.grid_shape[0] - 1, pad.grid_shape[1]), pad.n_walls)
  big = max(seeds, key=lambda s: arena.make_course('tiny-compound', s).grid.shape[0])
  with pytest.raises(ConfigError, match='needs a grid'):
    arena.make_course('tiny-compound', big, small)
  few = min(len(arena.make_course('tiny-compound', s).walls) for s in seeds) - 1
  with pytest.raises(ConfigError, match='room for'):
    arena.make_course('tiny-compound', 0, (pad.grid_shape[0], pad.grid_shape[1], few))
  with pytest.raises(ConfigError, match='layout_pad'):
    mjxnav.make('turtlebot-tiny-compound', layout_pad=(20, 20))
  # As a run's JSON settings give it back: a list.
  env = mjxnav.make('turtlebot-tiny-compound', layout_pad=list(pad.as_tuple()), obs='lidar',
                    lidar_rays=8)
  assert env.config.layout_pad == pad.as_tuple() and env.course.arrays['walls'].shape[0] == pad.n_walls


def test_layouts_as_data_play_as_envs_built_for_them(monkeypatch, tmp_path):
  """A layout sweep of the Turtlebot loads its policies once and compiles one
  evaluator for every layout. Each layout's episodes (selectors reading the camera,
  the course ahead, the region label) equal those of `make_evaluator` on an env built
  for that layout at the same pad, to the bit; and the pad changes nothing an episode
  sees, but a few pixels of distant floor."""
  from mjxnav import evaluation, hier
  from mjxnav.evaluation import cache, sweeps
  opts = dict(width=16, height=12)
  built = []

  def build(env_name, low, n_steps, meta_dir, single, kwargs, policies=None):
    env = mjxnav.make(env_name, **kwargs).unwrapped
    built.append(kwargs['course_seed'])
    meta = hier.MetaEnv(env, [hier.ConstantPolicy(turtlebot.FORWARD, 'forward'),
                              hier.ConstantPolicy(turtlebot.LEFT, 'left')], n_steps)
    return meta, {'sight': baselines.sight_selector(env, [0, 1], threshold=0.5),
                  'ahead': baselines.lookahead_selector(env, [0, 1], 0.3),
                  'region': baselines.region_selector([1, 0]),
                  'forward alone': baselines.constant_selector(0)}, ['forward', 'left']

  saved = {}
  save = cache.save_results
  monkeypatch.setattr(sweeps, 'build', build)
  monkeypatch.setattr(cache, 'save_results',
                      lambda path, key, res: (saved.setdefault(path.stem, res), save(path, key, res)))
  made = []
  make = evaluation.make_evaluator
  monkeypatch.setattr(sweeps, 'make_evaluator', lambda *a, **k: made.append(make(*a, **k)) or made[-1])
  evaluation.sweep_layouts('turtlebot-tiny-compound', ['forward', 'left'], None, str(tmp_path),
                           [0, 3], episodes=4, env_kwargs=opts, n_steps=2)
  assert built == [0] and len(made) == 1 and made[0].jitted._cache_size() == 1
  pad = arena.padding_for('tiny-compound', 3).as_tuple()
  own = evaluation.make_evaluator(*build('turtlebot-tiny-compound', None, 2, None, None,
                                   {**opts, 'course_seed': 3, 'layout_pad': pad})[:2], 4,
                            keep_traces=0)(jax.random.PRNGKey(0))
  for name, r in own.items():
    for field in ('returns', 'success', 'length', 'collision', 'end_xy', 'end_progress',
                  'end_active'):
      np.testing.assert_array_equal(getattr(saved['layout3'][name], field), getattr(r, field),
                                    f'{name} {field}')
  # The two layouts part (layout 3 turns a cell sooner): the evaluator did play layout
  # 3, not its builder's layout 0.
  assert not np.array_equal(saved['layout0']['forward alone'].end_xy, own['forward alone'].end_xy)
  # Padded or not, the same frames but where the floor is far: there the coarse mip
  # levels of the bigger floor texture average other texels (non-power-of-two levels;
  # at 16x12, 4 pixels of 3,072 from these 16 resets, 3 levels apart).
  plain = mjxnav.make('turtlebot-tiny-compound', course_seed=3, **opts).unwrapped
  padded = mjxnav.make('turtlebot-tiny-compound', course_seed=3, layout_pad=pad, **opts).unwrapped
  keys = jax.random.split(jax.random.PRNGKey(1), 16)
  a, b = (np.asarray(jax.jit(jax.vmap(lambda k, e=e: e.reset(k).obs))(keys)).astype(int)
          for e in (plain, padded))
  differ = np.any(a != b, axis=-1)
  assert differ.mean() < 5e-3 and np.abs(a - b).max() <= 8
  assert not differ[:, 8:].any()  # the floor near the robot (bottom third) is the same
  with pytest.raises(ConfigError, match='layout_pad'):
    plain.layout_arrays()
  with pytest.raises(ConfigError, match='same course'):
    with padded.use_layout(mjxnav.make('turtlebot-tiny-compound', layout_pad=(20, 20, 30),
                                       **opts).unwrapped.layout_arrays()):
      pass
  with pytest.raises(ConfigError, match='takes a layout'):
    made[0](jax.random.PRNGKey(0))


def test_a_layout_pool_plays_each_episode_on_the_layout_it_drew():
  """`layout_pool`: each reset draws a layout (info['layout']) and the episode is that
  layout's, to the bit: frames (the layouts' floor textures sit in one array, at
  offsets), rewards, ends, progress, against the layout run as data by an env of the
  same pad (itself equal to an env built for the layout: the test above)."""
  from mjxnav import evaluation
  opts = dict(width=16, height=12)
  pool = mjxnav.make('turtlebot-tiny-compound', layout_pool=(0, 3), **opts).unwrapped
  assert isinstance(pool, turtlebot.LayoutPoolEnv) and pool.pool == (0, 3)
  one = mjxnav.make('turtlebot-tiny-compound', layout_pad=pool.config.layout_pad, **opts).unwrapped
  actions = jnp.array([0] * 25 + [1] * 4 + [0] * 11, jnp.int32)

  def episode(env, key):
    s0 = env.reset(key)

    def body(s, a):
      s = env.step(s, a)
      return s, (s.obs, s.reward, s.done, s.info['progress'])
    return (s0.obs,) + jax.lax.scan(body, s0, actions)[1]

  def on_layout(key, arrays):
    with one.use_layout(arrays):
      return episode(one, key)

  keys = jax.random.split(jax.random.PRNGKey(0), 6)
  got, drawn = jax.jit(jax.vmap(lambda k: (episode(pool, k), pool.reset(k).info['layout'])))(keys)
  drawn = np.asarray(drawn)
  assert set(drawn.tolist()) == {0, 1}  # both layouts drawn
  play = jax.jit(jax.vmap(on_layout, in_axes=(0, None)))
  # The pool splits the reset key: the layout from one half, the episode from the other.
  rest = jax.vmap(lambda k: jax.random.split(k)[1])(keys)
  ends, nbytes = [], 0
  for i, seed in enumerate(pool.pool):
    env = mjxnav.make('turtlebot-tiny-compound', course_seed=seed,
                      layout_pad=pool.config.layout_pad, **opts).unwrapped
    want = play(rest, env.layout_arrays())
    for a, b in zip(got, want):
      np.testing.assert_array_equal(np.asarray(a)[drawn == i], np.asarray(b)[drawn == i])
    ends.append(np.asarray(want[1]).sum(1))
    nbytes += sum(x.nbytes for x in jax.tree.leaves(env.layout_arrays()))
  # Every layout's tables once, textures included: nothing copied per layout or env.
  assert pool.table_bytes == nbytes
  assert not np.array_equal(ends[0], ends[1])  # the layouts' episodes differ
  assert 'layout_pool' not in evaluation.eval_env_kwargs(
      hier.MetaSpec('turtlebot-tiny-compound', low=('x',), env_kwargs={'layout_pool': (0, 3), 'width': 16}), None)
  with pytest.raises(ConfigError, match='distinct'):
    mjxnav.make('turtlebot-tiny-compound', layout_pool=(3, 3))
