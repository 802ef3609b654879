"""turtlebot-dynamic against hand-computed obstacle motion, distances, C MuJoCo's mj_ray
and hand-made LIDAR scans."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjxnav
from mjxnav import arena, baselines, evaluation, hier
from mjxnav._mjx import mujoco
from mjxnav.envs import dynamic, turtlebot
from mjxnav.envs.base import yaw_quat, quat_mul
from mjxnav.renderer import lidar_angles

A = 0.36  # the default sweep amplitude (m)
HALF = 0.075  # half the default box side (m)


@pytest.fixture(scope='session')
def tiny():
  """The tiny dynamic course (5 cells of 1 m along +x, one moving box at x = 2), no start
  jitter, with jitted reset, step, make_data and the obstacle info."""
  env = mjxnav.make('turtlebot-dynamic-tiny', start_jitter_xy=0.0, start_jitter_yaw=0.0)
  return (env, jax.jit(env.reset), jax.jit(env.step),
          jax.jit(lambda q, m: env.make_data(q, mocap_pos=m)))


def _place(env, make, state, xy, yaw, speed, phase):
  """`state` with the robot at (xy, yaw) and the box given `speed`/`phase` at t = 0."""
  qpos = np.asarray(state.pipeline_state.qpos).copy()
  qpos[:2] = xy
  qpos[3:7] = np.asarray(quat_mul(yaw_quat(jnp.float32(yaw)), env._quat0))
  speed, phase = jnp.array([speed], jnp.float32), jnp.array([phase], jnp.float32)
  data = make(jnp.asarray(qpos, jnp.float32), env.obstacle_positions(0.0, speed, phase))
  info = dict(state.info, obstacle_speed=speed, obstacle_phase=phase,
              step_count=jnp.zeros((), jnp.int32))
  return state.replace(pipeline_state=data, info=info)


def _box_offset_by_hand(t, speed, phase):
  """The box's offset across the corridor: it starts at -A + 4A * phase (going up) or
  3A - 4A * phase (going down) and bounces between -A and +A at `speed`."""
  pos = -A + 4 * A * phase if phase < 0.5 else 3 * A - 4 * A * phase
  vel = speed if phase < 0.5 else -speed
  for _ in range(int(round(t / 0.01))):  # 1 cm/s steps of 0.01 s, reflecting at the ends
    pos += vel * 0.01
    if pos > A:
      pos, vel = 2 * A - pos, -vel
    elif pos < -A:
      pos, vel = -2 * A - pos, -vel
  return pos


def test_obstacles_move_as_configured(tiny):
  env, reset, step, make = tiny
  c = env.config
  assert env.dt == pytest.approx(0.2)
  state = reset(jax.random.PRNGKey(0))
  sp, ph = np.asarray(state.info['obstacle_speed']), np.asarray(state.info['obstacle_phase'])
  assert c.speed_min <= sp[0] <= c.speed_max and 0 <= ph[0] < 1
  # At reset the box is at p(0), both in the info and in the kinematics.
  np.testing.assert_allclose(np.asarray(state.info['obstacle_xy'][0]),
                             [2.0, _box_offset_by_hand(0.0, sp[0], ph[0])], atol=1e-5)
  # A chosen speed and phase: from offset 0 going left (+y) at 0.1 m/s.
  state = _place(env, make, state, (0.0, 0.0), 0.0, 0.1, 0.25)
  box_geom = env.mj_model.geom('obstacle0').id
  seen = {}
  for j in range(1, 31):
    state = step(state, jnp.int32(turtlebot.LEFT))  # circle at the start, far from the box
    seen[j] = (np.asarray(state.info['obstacle_xy'][0]), np.asarray(state.pipeline_state.mocap_pos[0]),
               np.asarray(state.pipeline_state.geom_xpos[box_geom]))
  assert int(state.info['step_count']) == 30
  for j, want_y in ((5, 0.1), (18, 0.36), (23, 0.26), (30, 0.12)):  # t = 0.2 j s
    assert _box_offset_by_hand(0.2 * j, 0.1, 0.25) == pytest.approx(want_y, abs=1e-6)
    info_xy, mocap, geom = seen[j]
    np.testing.assert_allclose(info_xy, [2.0, want_y], atol=1e-5)
    np.testing.assert_allclose(mocap, [2.0, want_y, 0.15], atol=1e-5)
    np.testing.assert_allclose(geom, [2.0, want_y, 0.15], atol=1e-5)  # what the LIDAR sees
  assert state.done == 0


def test_obstacles_are_deterministic_per_key(tiny):
  env, reset, step, _ = tiny

  def run(key):
    s = reset(key)
    for _ in range(6):
      s = step(s, jnp.int32(turtlebot.LEFT))
    return np.asarray(s.info['obstacle_speed']), np.asarray(s.info['obstacle_xy']), np.asarray(s.obs)

  a, b, c = run(jax.random.PRNGKey(7)), run(jax.random.PRNGKey(7)), run(jax.random.PRNGKey(8))
  for x, y in zip(a, b):
    np.testing.assert_array_equal(x, y)
  assert a[0][0] != c[0][0] and not np.allclose(a[1], c[1])
  draw = jax.jit(jax.vmap(lambda k: env._scene_reset(k)[1]['obstacle_speed']))
  speeds = np.asarray(draw(jax.random.split(jax.random.PRNGKey(1), 64)))[:, 0]
  assert len(np.unique(speeds)) == 64
  assert env.config.speed_min <= speeds.min() and speeds.max() <= env.config.speed_max


def test_layout_of_the_full_course():
  cfg = dynamic.DynamicConfig()
  course = arena.make_course(cfg.course, cfg.course_seed)
  lay = dynamic.ObstacleLayout.build(course, cfg)
  assert lay.count == cfg.n_moving + cfg.n_static and lay.moving.sum() == cfg.n_moving
  cells = np.sort(lay.cell)
  assert np.all(np.diff(cells) >= 2) and cells.min() >= 2 and cells.max() <= course.n - 3
  for k, cell in enumerate(lay.cell):  # straight cells; `across` is left of the path
    d = course.cells[cell + 1] - course.cells[cell]
    np.testing.assert_array_equal(course.cells[cell] - course.cells[cell - 1], d)
    np.testing.assert_allclose(lay.across[k], [-d[1], d[0]])
  # Static boxes stand still, beside the centreline, on alternating sides.
  sp = jnp.where(jnp.asarray(lay.moving), 0.1, 0.0)
  ph = jnp.full((lay.count,), 0.3)
  p0, p1 = np.asarray(lay.positions(0.0, sp, ph)), np.asarray(lay.positions(7.3, sp, ph))
  static = ~lay.moving
  np.testing.assert_allclose(p0[static], p1[static])
  off = np.sum((p0[static, :2] - lay.centre[static]) * lay.across[static], -1)
  np.testing.assert_allclose(np.abs(off), cfg.static_offset, atol=1e-6)
  assert set(np.sign(off)) == {-1.0, 1.0}
  assert not np.allclose(p0[lay.moving], p1[lay.moving])
  # Footprint distances by hand: 0.3 m in front of a box face, and at a corner.
  xy = jnp.array([[2.0, 0.0]])
  np.testing.assert_allclose(np.asarray(lay.distances(jnp.array([1.6, 0.0]), xy)),
                             [2.0 - HALF - 1.6], atol=1e-6)
  np.testing.assert_allclose(np.asarray(lay.distances(jnp.array([1.825, 0.175]), xy)),
                             [math.hypot(0.1, 0.1)], atol=1e-6)


def test_collision_with_a_moving_box_ends_the_episode(tiny):
  env, reset, step, make = tiny
  cd = env.config.collision_distance
  s0 = reset(jax.random.PRNGKey(0))
  # The robot circles in the box's strip near the right wall; the box comes down at
  # 0.1 m/s from offset 0.30 (phase 0.5 + (1 - 0.30/A)/4: going -y).
  phase = 0.5 + (1 - 0.30 / A) / 4
  state = _place(env, make, s0, (2.0, -0.3), 0.0, 0.1, phase)
  site = env.mj_model.site('lidar').id
  prev_gap = None
  for j in range(1, 60):
    state = step(state, jnp.int32(turtlebot.LEFT))
    xy = np.asarray(state.pipeline_state.site_xpos[site, :2])
    box = np.array([2.0, 0.30 - 0.1 * 0.2 * j])  # by hand: 2 cm down per step
    q = np.abs(xy - box) - HALF
    gap = np.linalg.norm(np.maximum(q, 0)) + min(q.max(), 0)
    walls = float(env.course.wall_distance(jnp.asarray(xy)))
    if state.done:
      break
    assert gap >= cd - 1e-4 and state.reward != -200.0
    prev_gap = gap
  assert state.done == 1 and state.info['collision'] == 1 and state.reward == -200.0
  assert gap < cd <= prev_gap + 1e-4 and walls > cd  # the box did it, not a wall
  assert float(state.info['min_range']) == pytest.approx(gap, abs=1e-4)
  assert 5 < j < 25
  # Driving straight at a box parked in the corridor collides on the first step that
  # brings the site within collision_distance of its face ...
  s = _place(env, make, s0, (0.0, 0.0), 0.0, 0.0, 0.25)
  rewards = []
  for _ in range(80):
    s = step(s, jnp.int32(turtlebot.FORWARD))
    rewards.append(float(s.reward))
    if s.done:
      break
  assert s.info['collision'] == 1 and rewards[-1] == -200.0
  site_x = float(s.pipeline_state.site_xpos[site, 0])
  assert 2.0 - HALF - cd < site_x < 2.0 - HALF - cd + 0.06  # 5 cm per step
  # ... and passes it parked at the far side (offset +A: phase 0.5), to the goal.
  s = _place(env, make, s0, (0.0, 0.0), 0.0, 0.0, 0.5)
  for _ in range(100):
    s = step(s, jnp.int32(turtlebot.FORWARD))
    if s.done:
      break
  assert s.info['success'] == 1 and s.info['collision'] == 0


def test_lidar_sees_the_moving_box(tiny):
  env, reset, step, make = tiny
  n = env.config.lidar_rays
  s0 = reset(jax.random.PRNGKey(0))
  # Box straight ahead (offset 0 going +y at 0.1 m/s), the robot at x = 1.2 facing +x,
  # yawed a little so rays are not axis-aligned.
  state = _place(env, make, s0, (1.2, 0.05), 0.1, 0.1, 0.25)
  prev = step(state, jnp.int32(turtlebot.LEFT))
  state = step(prev, jnp.int32(turtlebot.LEFT))
  data = state.pipeline_state
  scan = np.asarray(state.obs)
  assert scan.shape == (2 * n,)
  # Stacked oldest first: the older half is the previous step's newest scan.
  np.testing.assert_array_equal(scan[:n], np.asarray(prev.obs)[n:])
  # Oracle: C MuJoCo's mj_ray from the site on the same pose, the robot excluded.
  m = env.mj_model
  d = mujoco.MjData(m)
  d.qpos[:] = np.asarray(data.qpos)
  d.mocap_pos[:] = np.asarray(data.mocap_pos)
  mujoco.mj_forward(m, d)
  # MJX's kinematics of the step ran before its last integration: compare from there.
  np.testing.assert_allclose(d.geom_xpos[m.geom('obstacle0').id], np.asarray(data.geom_xpos[m.geom('obstacle0').id]), atol=1e-6)
  s = m.site('lidar').id
  origin = np.asarray(data.site_xpos[s], np.float64)
  mat = np.asarray(data.site_xmat[s], np.float64).reshape(3, 3)
  ang = lidar_angles(n)
  dirs = np.stack([np.cos(ang), np.sin(ang), 0 * ang], -1) @ mat.T
  groups = np.array([1, 1, 1, 0, 0, 0], np.uint8)
  gid = np.zeros(1, np.int32)
  base = m.body('base').id
  ref, hit = [], []
  for v in dirs:
    t = mujoco.mj_ray(m, d, origin, v, groups, 1, base, gid)
    ref.append(t if t >= 0 else np.inf)
    hit.append(int(gid[0]))
  ref = np.clip(np.array(ref), env.config.lidar_min_range, env.config.lidar_max_range)
  newest = scan[n:]
  np.testing.assert_allclose(newest, ref, atol=1e-4)
  on_box = np.array(hit) == m.geom('obstacle0').id
  assert on_box.sum() >= 3  # the box fills a few degrees straight ahead
  # By hand: the ray that points along +x hits the box's -x face at x = 2 - HALF.
  box = np.asarray(state.info['obstacle_xy'][0])
  yaw = math.atan2(mat[1, 0], mat[0, 0])
  i = int(round((-yaw % (2 * np.pi)) / (2 * np.pi / n))) % n
  t_hand = (2.0 - HALF - origin[0]) / dirs[i, 0]  # the plane of the box's -x face
  y_hit = origin[1] + t_hand * dirs[i, 1]
  assert abs(y_hit - box[1]) < HALF
  assert newest[i] == pytest.approx(t_hand, abs=1e-4)


def test_dead_reckoning_and_behaviours(tiny):
  env, reset, step, make = tiny
  pol = baselines.named_policies(env)
  drive, yld = pol['drive'], pol['yield']
  assert isinstance(drive, hier.LowLevelPolicy) and isinstance(yld, hier.LowLevelPolicy)
  # The odometry's turn per action matches MJX over a circle (TURN_EFFICIENCY).
  s = _place(env, make, reset(jax.random.PRNGKey(0)), (0.0, 0.0), 0.0, 0.0, 0.5)
  yaws = [float(s.info['yaw'])]
  for _ in range(20):
    s = step(s, jnp.int32(turtlebot.LEFT))
    yaws.append(float(s.info['yaw']))
  turned = np.unwrap(yaws)[-1] - yaws[0]
  assert turned == pytest.approx(20 * drive.turn_step, abs=0.05)
  assert drive.turn_step == pytest.approx(
      dynamic.TURN_EFFICIENCY * env.config.turn_rate * env.dt)

  # Hand-made scans of a straight corridor (walls at y = +-0.48) seen from y = 0 with
  # the robot turned by `yaw` from the corridor's axis.
  n = drive.n_rays
  ang = lidar_angles(n)

  def corridor_scan(yaw, y=0.0, box=None):
    a = ang + yaw
    r = np.full(n, drive.max_range)
    with np.errstate(divide='ignore'):
      up, down = (0.48 - y) / np.sin(a), (-0.48 - y) / np.sin(a)
    r = np.where(np.sin(a) > 1e-9, np.minimum(r, up), r)
    r = np.where(np.sin(a) < -1e-9, np.minimum(r, down), r)
    if box is not None:  # a wall across the corridor `box` m ahead
      with np.errstate(divide='ignore'):
        ahead = box / np.cos(a)
      r = np.where(np.cos(a) > 1e-9, np.minimum(r, ahead), r)
    return jnp.asarray(np.concatenate([r, r]), jnp.float32)

  st = drive.init(jax.random.PRNGKey(0))
  # Heading 0.4 rad left of the travel direction: turn right; aligned: forward.
  a, st2 = drive.act(dict(st, yaw=jnp.float32(0.4)), corridor_scan(0.4), None)
  assert int(a) == turtlebot.RIGHT
  assert float(st2['yaw']) == pytest.approx(0.4 - drive.turn_step)
  a, st2 = drive.act(st, corridor_scan(0.0), None)
  assert int(a) == turtlebot.FORWARD and float(st2['yaw']) == 0.0
  # Facing backwards after yielding: turn, not drive back down the corridor.
  a, _ = drive.act(dict(st, yaw=jnp.float32(3.0)), corridor_scan(3.0), None)
  assert int(a) != turtlebot.FORWARD
  # Yield: near the right wall it circles left, and keeps that turn once chosen.
  a, sy = yld.act(st, corridor_scan(0.0, y=-0.3), None)
  assert int(a) == turtlebot.LEFT and int(sy['dir']) == turtlebot.LEFT
  a, sy = yld.act(sy, corridor_scan(0.0, y=0.3), None)
  assert int(a) == turtlebot.LEFT and float(sy['ref']) == float(st['ref'])
  a, _ = yld.act(st, corridor_scan(0.0, y=0.3), None)
  assert int(a) == turtlebot.RIGHT


def test_threat_info_and_handcrafted_switcher(tiny):
  env, reset, step, make = tiny
  info_fn = jax.jit(env._obstacle_info)
  s0 = reset(jax.random.PRNGKey(0))
  site = env.mj_model.site('lidar').id

  def threat(robot_x, offset, going_up):
    # phase for `offset` going up (phase < 0.5) or down; t = 0.
    phase = (offset + A) / (4 * A) if going_up else 0.5 + (A - offset) / (4 * A)
    s = _place(env, make, s0, (robot_x, 0.0), 0.0, 0.1, phase)
    info = dict(s.info, progress=env.course.progress(s.pipeline_state.qpos[:2]))
    out = info_fn(s.pipeline_state, info)
    sx = np.asarray(s.pipeline_state.site_xpos[site, :2])
    q = np.abs(sx - np.array([2.0, offset])) - HALF
    return float(out['threat_distance']), float(np.linalg.norm(np.maximum(q, 0)))

  far = dynamic.NO_OBSTACLE
  got, want = threat(1.4, 0.0, True)          # in the robot's line
  assert got == pytest.approx(want, abs=1e-5)
  got, want = threat(1.4, 0.25, False)        # beside it, coming toward it
  assert got == pytest.approx(want, abs=1e-5)
  assert threat(1.4, 0.25, True)[0] == far    # beside it, moving away
  assert threat(1.4, -0.3, False)[0] == far   # on the other side, moving away
  assert threat(1.9, 0.0, True)[0] == far     # already in the strip: drive on
  low = ['drive', 'yield']
  select = baselines.threat_selector(env, low)
  d = env.config.yield_distance
  pick = lambda v: int(select(None, {'threat_distance': jnp.float32(v)}, None))
  assert pick(d - 0.01) == 1 and pick(d + 0.01) == 0 and pick(far) == 0
  # eval-table uses it, and labels the env's named policies by name.
  meta, selectors, names = evaluation.build('turtlebot-dynamic-tiny', low, 2, None)
  assert names == ['drive', 'yield'] and meta.share_state
  assert list(selectors) == [evaluation.HANDCRAFTED, 'drive alone', 'yield alone']
  assert 'threat_distance' in jax.eval_shape(meta.reset, jax.random.PRNGKey(0)).info


def test_a_layout_pool_plays_each_episode_on_its_layout_and_obstacles():
  """`layout_pool` on the dynamic env: each layout brings its own obstacles (their
  cells come from its path). The layout run as data plays, to the bit, the episode an
  env built for it plays (LIDAR scans, rewards, ends, the boxes' positions, the
  switcher's threat distance); an episode of the pool plays the one of the layout it
  drew, its rewards and ends to the bit, its floats to rounding (each env's obstacles
  are a batched operand there: 5e-7 m apart, 3e-6 m in a range)."""
  opts = dict(random_start_fraction=0.5)
  pool = mjxnav.make('turtlebot-dynamic', layout_pool=(3, 7), **opts).unwrapped
  assert isinstance(pool, dynamic.DynamicPoolEnv) and pool.pool == (3, 7)
  built = [mjxnav.make('turtlebot-dynamic', course_seed=s, layout_pad=pool.config.layout_pad,
                       **opts).unwrapped for s in pool.pool]
  assert not np.array_equal(built[0].obstacles.centre, built[1].obstacles.centre)
  # Random starts: the first 8 cells (floor(0.5 x 14) + 1) without an obstacle.
  for env in built:
    cells = [int(np.argmin(np.linalg.norm(env.course.centres - xy, axis=-1)))
             for xy in np.asarray(env._start_xy)]
    want = [k for k in range(14) if k not in set(env.obstacles.cell.tolist())][:8]
    assert cells == want
  actions = jnp.array([0] * 30 + [1] * 5 + [0] * 15, jnp.int32)

  def episode(env, key):
    def body(s, a):
      s = env.step(s, a)
      return s, (s.obs, s.reward, s.done, s.info['obstacle_xy'], s.info['threat_distance'])
    return jax.lax.scan(body, env.reset(key), actions)[1]

  keys = jax.random.split(jax.random.PRNGKey(2), 6)
  got, drawn = jax.jit(jax.vmap(lambda k: (episode(pool, k), pool.reset(k).info['layout'])))(keys)
  drawn = np.asarray(drawn)
  assert set(drawn.tolist()) == {0, 1}
  rest = jax.vmap(lambda k: jax.random.split(k)[1])(keys)  # the pool's episode key

  def as_data(key, arrays):
    with built[0].use_layout(arrays):
      return episode(built[0], key)
  play_as_data = jax.jit(jax.vmap(as_data, in_axes=(0, None)))
  for i, env in enumerate(built):
    want = jax.jit(jax.vmap(lambda k, env=env: episode(env, k)))(rest)
    data = play_as_data(rest, built[0].layout_arrays_of(pool.pool[i]))
    for a, b, c in zip(got, want, data):
      np.testing.assert_array_equal(np.asarray(c), np.asarray(b))
      np.testing.assert_allclose(np.asarray(a)[drawn == i], np.asarray(b)[drawn == i],
                                 rtol=0, atol=1e-5)
    for a, b in zip(got[1:3], want[1:3]):  # rewards, ends
      np.testing.assert_array_equal(np.asarray(a)[drawn == i], np.asarray(b)[drawn == i])
  # The boxes stand where each layout put them: at the drawn layout's cells.
  xy0 = np.asarray(got[3])[:, 0]
  for j, i in enumerate(drawn):
    across = built[i].obstacles.across
    np.testing.assert_allclose(np.abs(np.sum((xy0[j] - built[i].obstacles.centre) *
                                             across[:, ::-1], -1)), 0, atol=1e-5)
