"""The hexapod model, courses and env: MJX against C MuJoCo, and the gaits in simulation.

Two batched rollouts (compiled once per session) carry the simulation tests:
  flat     fast, high, and alternating gaits for 20 s on flat ground;
  terrain  fast, high and a region switcher on the terrain course for 14 s, plus three
           envs started fallen over, lying on the ground, and blown up.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjxnav
from mjxnav import baselines, cpg, evaluation, hier
from mjxnav._mjx import mujoco, mjx
from mjxnav.envs import hexapod
from mjxnav.envs.base import INFO_KEYS, MAX_FINITE_QVEL
from mjxnav.errors import ConfigError

DT = cpg.CONTROL_DT
FLAT_STEPS = 1000      # 20 s
TERRAIN_STEPS = 700    # 14 s
ALTERNATE_EVERY = 100  # steps (2 s) between gait switches in the flat run


@pytest.fixture(scope='session')
def terrain_env():
  return mjxnav.make('hexapod-terrain', obs='proprio', reset_noise=0.0)


@pytest.fixture(scope='session')
def flat_env():
  return mjxnav.make('hexapod-flat', obs='proprio', reset_noise=0.0)


@pytest.fixture(scope='session')
def flat_run(flat_env):
  # plan: 0 fast, 1 high, 2 alternate (fast first).
  def choose(plan, t, state):
    return jnp.where(plan == 2, (t // ALTERNATE_EVERY) % 2, plan)

  run = jax.jit(lambda plans: hexapod.gait_rollout(flat_env, choose, plans, FLAT_STEPS))
  final, trace = run(jnp.array([0, 1, 2]))
  return final, jax.tree.map(np.asarray, trace)


TERRAIN_CASES = ('fast', 'high', 'switcher', 'flipped', 'lying', 'blown_up')


@pytest.fixture(scope='session')
def terrain_run(terrain_env):
  env = terrain_env
  n = len(TERRAIN_CASES)
  qpos = np.tile(env.init_qpos, (n, 1))
  qvel = np.zeros((n, env.mj_model.nv), np.float32)
  i = TERRAIN_CASES.index('flipped')
  qpos[i, 2], qpos[i, 3:7] = 0.2, (0.0, 1.0, 0.0, 0.0)  # upside down, 0.2 m up
  i = TERRAIN_CASES.index('lying')
  qpos[i, 2] = 0.03  # torso capsule (radius 0.03) on the ground ...
  qpos[i, 8::3] = 1.3  # ... knees up, so the feet are off the ground
  qvel[TERRAIN_CASES.index('blown_up'), 0] = 5 * MAX_FINITE_QVEL
  # plan: the gait for region 0 (flat) and region 1 (obstacle zone).
  plans = jnp.array([[0, 0], [1, 1], [0, 1], [0, 0], [0, 0], [0, 0]])

  def choose(plan, t, state):
    return plan[jnp.clip(state.info['region'], 0, 1)]

  def run(plans, qpos, qvel):
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    states = jax.vmap(env.reset_to)(keys, qpos, qvel)
    return hexapod.gait_rollout(env, choose, plans, TERRAIN_STEPS, states=states)

  final, trace = jax.jit(run)(plans, qpos, qvel)
  return final, jax.tree.map(np.asarray, trace)


def _case(trace, name):
  i = TERRAIN_CASES.index(name)
  return {k: v[i] for k, v in trace.items()}


def _first(flags):
  hits = np.nonzero(flags > 0)[0]
  return int(hits[0]) if hits.size else None


# -- model and physics --------------------------------------------------------------


def test_model_key_numbers(terrain_env):
  m = terrain_env.mj_model
  assert m.nu == 18 and m.nq == 25 and m.nv == 24
  assert 1.8 < m.body_subtreemass[terrain_env.torso_id] < 2.5  # kg
  assert m.opt.timestep * terrain_env.n_substeps == pytest.approx(DT)
  assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, 'head') >= 0
  # Only the sphere feet and the torso capsule can touch the world geometry.
  touching = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)
              if m.geom_conaffinity[g] & 1 and m.geom_bodyid[g] != 0}
  assert touching == {f'leg{i}_foot' for i in range(1, 7)} | {'torso_collision'}
  # Tripod A = legs 1, 3, 5 is left-front, left-rear, right-middle.
  legs = [m.body(f'leg{i}_coxa').pos for i in (1, 3, 5)]
  assert legs[0][0] > 0 < legs[0][1] and legs[1][0] < 0 < legs[1][1]
  assert legs[2][0] == pytest.approx(0) and legs[2][1] < 0


def test_mjx_matches_c_mujoco_at_the_obstacle(terrain_env):
  env = terrain_env
  m = env.mj_model
  targets, _ = cpg.schedule_targets(env.gait_policies(), np.zeros(160, np.int32))
  targets = np.asarray(targets)
  d = mujoco.MjData(m)
  d.qpos[:] = env.init_qpos
  d.qpos[0] = 0.2
  # Walk 3 s in C MuJoCo, up to the block: a front foot then presses on its face.
  for k in range(150):
    d.ctrl[:] = targets[k]
    for _ in range(env.n_substeps):
      mujoco.mj_step(m, d)
  geoms = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for c in d.contact
           for g in c.geom}
  assert 'obstacle' in geoms and 'floor' in geoms
  md = mjx.put_data(m, d)
  step = jax.jit(mjx.step)
  for k in range(150, 160):  # 40 physics steps, compared after each control step
    d.ctrl[:] = targets[k]
    md = md.replace(ctrl=jnp.asarray(targets[k], md.ctrl.dtype))
    for _ in range(env.n_substeps):
      mujoco.mj_step(m, d)
      md = step(env.mjx_model, md)
    np.testing.assert_allclose(np.asarray(md.qpos), d.qpos, atol=2e-3)
    np.testing.assert_allclose(np.asarray(md.qvel), d.qvel, atol=5e-2)


def test_reset_and_step_trace_alike(terrain_env):
  env = terrain_env
  s0 = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  s1 = jax.eval_shape(env.step, s0, jax.ShapeDtypeStruct((18,), jnp.float32))
  assert jax.tree.structure(s0) == jax.tree.structure(s1)
  for a, b in zip(jax.tree.leaves(s0), jax.tree.leaves(s1)):
    assert (a.shape, a.dtype, a.weak_type) == (b.shape, b.dtype, b.weak_type)
  assert s0.obs.shape == (hexapod.PROPRIO_SIZE,) and s0.obs.dtype == jnp.float32
  assert set(INFO_KEYS) | {'rng'} <= set(s0.info)


# -- course ---------------------------------------------------------------------------


def test_course_regions_and_progress(terrain_env):
  course = terrain_env.course
  assert course.region_names == ('flat', 'obstacle')
  x0, length, height = course.obstacle
  lo, hi = course.zone
  xy = jnp.array([[0.0, 0.0], [lo - 0.01, 0.0], [lo + 0.01, 0.1], [x0 + length, 0.0],
                  [hi + 0.01, 0.0], [1.0, 0.6], [course.goal_x, 0.0], [5.0, 0.0]])
  region = jax.jit(course.region_at)(xy)
  np.testing.assert_array_equal(region, [0, 0, 1, 1, 0, -1, 0, -1])
  assert region.dtype == jnp.int32
  progress = jax.jit(course.progress)(xy)
  np.testing.assert_allclose(progress, [0, (lo - 0.01) / 1.8, (lo + 0.01) / 1.8,
                                        (x0 + length) / 1.8, (hi + 0.01) / 1.8, 1 / 1.8,
                                        1, 1], rtol=1e-6)
  ground = course.ground_height(jnp.array([[x0 - 0.01, 0.0], [x0 + 0.01, 0.0]]))
  np.testing.assert_allclose(ground, [0.0, height])
  # The MJCF block is where the course says.
  m = terrain_env.mj_model
  g = m.geom('obstacle')
  np.testing.assert_allclose(g.pos[[0, 2]] - g.size[[0, 2]], [x0, 0.0], atol=1e-9)
  np.testing.assert_allclose(2 * g.size[[0, 2]], [length, height], atol=1e-9)


# -- gaits in simulation --------------------------------------------------------------


def test_flat_fast_gait_is_much_faster_and_nothing_falls(flat_run, flat_env):
  final, tr = flat_run
  x = tr['xy'][:, :, 0]
  window = slice(150, 450)  # 3-9 s: after the ramp-up, before the fast gait's goal
  speed = (x[:, window.stop] - x[:, window.start]) / ((window.stop - window.start) * DT)
  fast, high, alternate = speed
  assert fast >= 1.5 * high, f'fast {fast:.3f} m/s vs high {high:.3f} m/s'
  assert high > 0.08
  assert high < alternate < fast
  # 20 s of walking, with gait switches every 2 s in the third env: no fall, no fault,
  # no NaN, torso upright and at standing height.
  assert not tr['collision'].any() and not tr['fault'].any()
  assert tr['obs_finite'].all()
  assert tr['up_z'].min() > 0.95
  assert tr['torso_height'].min() > 0.09
  assert np.isfinite(np.asarray(final.pipeline_state.qpos)).all()
  # The walk is straight: lateral drift under 10% of the distance walked.
  drift = np.abs(tr['xy'][:, -1, 1] - tr['xy'][:, 0, 1])
  assert (drift < 0.1 * x[:, -1]).all()
  # The fast gait reaches the flat course's goal (success) and the others get there too.
  assert tr['success'][0].any() and _first(tr['success'][0]) * DT < 10.0


def test_foot_clearance_brackets_the_obstacle(flat_run, terrain_env):
  _, tr = flat_run
  h = terrain_env.config.obstacle_height
  clearance = tr['foot_height'][:, 150:].max(axis=1)  # (3 envs, 6 legs), steady walk
  assert (clearance[0] < 0.6 * h).all(), f'fast clearance {clearance[0]}'
  assert (clearance[1] > 1.5 * h).all(), f'high clearance {clearance[1]}'
  # In stance the feet are on the ground (touching within 3 mm).
  assert (tr['foot_height'][:, 150:].min(axis=1) < 0.003).all()


def test_terrain_fast_stalls_high_crosses_switcher_wins(terrain_run, terrain_env):
  _, tr = terrain_run
  course = terrain_env.course
  x0 = course.obstacle[0]
  fast, high, switch = (_case(tr, k) for k in ('fast', 'high', 'switcher'))
  for c in (fast, high, switch):
    assert not c['collision'].any() and not c['fault'].any() and c['obs_finite'].all()
    assert c['up_z'].min() > 0.85
  # The fast gait's feet hit the block's face: the torso never gets over it, and it
  # has stopped moving for the last 4 s.
  assert fast['xy'][:, 0].max() < x0
  assert np.ptp(fast['xy'][-200:, 0]) < 0.02
  assert not fast['success'].any()
  # The high gait crosses the block (torso 0.2 m past it: all feet off) within the
  # time limit, and reaches the goal later.
  limit = terrain_env.episode_length
  crossed = _first(high['xy'][:, 0] > x0 + course.obstacle[1] + 0.2)
  assert crossed is not None and crossed < limit
  t_high = _first(high['success'])
  assert t_high is not None
  # The switcher (fast, high in the obstacle zone, fast) reaches it sooner: within the
  # time limit, where the high gait has not got there yet.
  t_switch = _first(switch['success'])
  assert t_switch is not None and t_switch < 0.85 * t_high, (t_switch, t_high)
  assert t_switch < limit <= t_high
  gait, region = switch['gait'], switch['region']
  assert set(np.unique(gait)) == {0, 1}
  np.testing.assert_array_equal(gait[1:t_switch], region[:t_switch - 1] == 1)
  # Reward is forward progress: the episode's sum is 100 per metre walked.
  walked = switch['xy'][t_switch, 0] - terrain_env.init_qpos[0]
  assert switch['reward'][:t_switch + 1].sum() == pytest.approx(100 * walked, rel=1e-3)


def test_falls_and_faults_end_the_episode(terrain_run, terrain_env):
  _, tr = terrain_run
  penalty = terrain_env.config.fall_penalty
  for name in ('flipped', 'lying'):
    c = _case(tr, name)
    assert c['done'][0] == 1 and c['collision'][0] == 1 and c['fault'][0] == 0, name
    assert c['reward'][0] == pytest.approx(-penalty, abs=1.0)
  assert _case(tr, 'flipped')['up_z'][0] < 0
  assert _case(tr, 'lying')['up_z'][0] > 0.9  # upright but on the ground: too low
  c = _case(tr, 'blown_up')
  assert c['done'][0] == 1 and c['fault'][0] == 1 and c['collision'][0] == 0
  assert c['reward'][0] == 0 and c['obs_finite'].all()


def test_proprio_obs_matches_c_mujoco(flat_run, flat_env):
  final, _ = flat_run
  data = jax.tree.map(lambda x: np.asarray(x[2]), final.pipeline_state)  # alternating
  obs = np.asarray(final.obs[2])
  m = flat_env.mj_model
  d = mujoco.MjData(m)
  d.qpos[:], d.qvel[:] = data.qpos, data.qvel
  mujoco.mj_forward(m, d)
  rot = d.xmat[flat_env.torso_id].reshape(3, 3)
  expected = np.concatenate([d.qpos[7:], d.qvel[6:], rot.T @ [0, 0, -1], rot.T @ d.qvel[:3],
                             d.qvel[3:6], [d.xpos[flat_env.torso_id, 2]]])
  np.testing.assert_allclose(obs, expected, rtol=1e-4, atol=1e-4)


# -- config and registry -----------------------------------------------------------------


def test_registry_and_config_errors(flat_env, terrain_env):
  assert isinstance(flat_env, hexapod.HexapodEnv) and flat_env.course.name == 'flat'
  assert flat_env.course.obstacle is None and 'obstacle' not in {
      flat_env.mj_model.geom(g).name for g in range(flat_env.mj_model.ngeom)}
  assert terrain_env.action_size == 18 and terrain_env.observation_size == 46
  assert terrain_env.episode_length == 500 and flat_env.episode_length == 500
  assert terrain_env.dt == pytest.approx(DT)
  with pytest.raises(ConfigError, match='obs'):
    mjxnav.make('hexapod-flat', obs='lidar')
  with pytest.raises(ConfigError, match='valid keys'):
    mjxnav.make('hexapod-flat', wheels=4)
  with pytest.raises(ConfigError, match='fall_height'):
    hexapod.HexapodConfig(fall_height=0.2)
  assert mjxnav.make('hexapod-terrain', obs='proprio', episode_length=50).episode_length == 50


def test_gaits_plug_into_the_meta_env(terrain_env):
  named = baselines.named_policies(terrain_env)
  assert list(named) == ['fast', 'high']  # gait 0 = pi1, gait 1 = pi2
  meta = hier.MetaEnv(terrain_env, list(named.values()), n_steps=10)
  assert meta.share_state  # the oscillators carry over on a switch
  assert meta.num_actions == 2 and meta.episode_length == terrain_env.episode_length // 10
  assert evaluation.load_low_level('high', terrain_env) == named['high']


def test_rgb_camera_sees_the_course_as_mujoco_renderer_does():
  """The 'rgb' obs (JAX raycaster, dense) against mujoco.Renderer's segmentation of the
  same head-camera view, with the torso pitched up as on the block's edge."""
  env = mjxnav.make('hexapod-terrain', obs='rgb', reset_noise=0.0)
  s0 = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  s1 = jax.eval_shape(env.step, s0, jax.ShapeDtypeStruct((18,), jnp.float32))
  assert s0.obs.shape == s1.obs.shape == (48, 64, 3) == env.observation_size
  assert s0.obs.dtype == s1.obs.dtype == jnp.uint8
  m = env.mj_model
  d = mujoco.MjData(m)
  d.qpos[:] = env.init_qpos
  d.qpos[0], d.qpos[2] = 0.45, 0.14
  pitch = -0.15  # nose up
  d.qpos[3:7] = [np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0]
  mujoco.mj_forward(m, d)
  render = jax.jit(lambda dx: env.renderer.render(dx, segmentation=True))
  rgb, _, seg = (np.asarray(x) for x in render(mjx.put_data(m, d)))
  try:
    m_gl = hexapod.build_model(env.course, env.config)
    for g in range(m_gl.ngeom):  # hide the robot (group 5 is not drawn)
      if m_gl.body_rootid[m_gl.geom_bodyid[g]] == env.torso_id:
        m_gl.geom_group[g] = 5
    with mujoco.Renderer(m_gl, 48, 64) as gl:
      gl.enable_segmentation_rendering()
      gl.update_scene(d, 'head')
      s = gl.render()
  except Exception as e:  # noqa: BLE001 - any GL failure means "no GL here"
    pytest.skip(f'mujoco.Renderer unavailable (libosmesa6, MUJOCO_GL=osmesa): {e}')
  gl_seg = np.where(s[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), s[..., 0], -1)
  assert np.mean(seg == gl_seg) >= 0.98
  block = seg == m.geom('obstacle').id
  assert block.mean() > 0.1 and (seg == m.geom('floor').id).mean() > 0.2
  r, g, b = (rgb[..., i].astype(int) for i in range(3))
  assert (r[block] > g[block] + b[block]).mean() > 0.95  # the block is red


def test_render_command_draws_the_terrain_course(tmp_path):
  from mjxnav import cli, viz
  course = hexapod.make_course('terrain')
  fig = viz.course_figure(course)
  labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
  assert labels == ['obstacle region', 'block (6 cm)']
  png = tmp_path / 'map.png'
  assert cli.main(['render', '--env', 'hexapod-terrain', '--views', '0', '--out', str(png)]) == 0
  assert png.read_bytes()[:4] == b'\x89PNG'


def test_meta_env_renders_once_per_meta_step_for_open_loop_gaits():
  """CPG gaits ignore the camera: a MetaEnv renders only at the meta-step's end, and
  gives exactly what rendering at every low-level step gives."""
  env = mjxnav.make('hexapod-terrain', obs='rgb', width=16, height=12, reset_noise=0.0)
  gaits = list(baselines.named_policies(env).values())
  lazy = hier.MetaEnv(env, gaits, n_steps=3)
  eager = hier.MetaEnv(env, gaits, n_steps=3, lazy_obs=False)
  assert lazy.lazy_obs and not eager.lazy_obs

  def run(meta, key):
    s = meta.reset(key)
    out = []
    for a in (0, 1):
      s = meta.step(s, jnp.int32(a))
      out.append((s.obs, s.reward, s.done, s.info['xy']))
    return out

  key = jax.random.PRNGKey(0)
  fns = {name: jax.jit(lambda k, m=m: run(m, k)).lower(key).compile()
         for name, m in (('lazy', lazy), ('eager', eager))}
  got, want = fns['lazy'](key), fns['eager'](key)
  for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  assert np.asarray(got[1][0]).std() > 0  # a real image, not a blank
  # XLA counts a loop body once: the eager body holds a render, the lazy one none.
  flops = {k: f.cost_analysis()['flops'] for k, f in fns.items()}
  assert flops['lazy'] < 0.9 * flops['eager'], flops
  with pytest.raises(ConfigError, match='lazy_obs'):
    hier.MetaEnv(env, gaits, n_steps=3, trace_obs=True, lazy_obs=True)


def test_obstacle_x_moves_the_block_its_region_and_its_ground():
  """`obstacle_x` moves the block in the model (C `mj_ray` along the ground finds its
  face there), the obstacle region (0.35 m before the face to 0.25 m after the back)
  and the ground height; placements off the course are refused."""
  env = mjxnav.make('hexapod-terrain', obs='proprio', obstacle_x=1.1)
  m = env.mj_model
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  geomid = np.zeros(1, np.int32)
  dist = mujoco.mj_ray(m, d, np.array([0.0, 0.3, 0.03]), np.array([1.0, 0.0, 0.0]),
                       None, 1, -1, geomid)  # from beside the robot, along +x, robot excluded
  assert geomid[0] == m.geom('obstacle').id and dist == pytest.approx(1.1, abs=1e-6)
  xs = jnp.array([[0.74, 0.0], [0.76, 0.0], [1.64, 0.0], [1.66, 0.0]])
  np.testing.assert_array_equal(env.course.region_at(xs), [0, 1, 1, 0])
  ground = env.course.ground_height(jnp.array([[1.05, 0.0], [1.15, 0.0], [1.45, 0.0]]))
  np.testing.assert_allclose(ground, [0.0, 0.06, 0.0])
  for x in (0.5, 1.35):
    with pytest.raises(ConfigError, match='obstacle_x'):
      mjxnav.make('hexapod-terrain', obs='proprio', obstacle_x=x)
