"""Bad input: every case ends with exit status 2 and exactly one line on stderr,
`mjxnav <command>: error: ...`, that says what is wrong (and, where there is one, the
fix); never a traceback. The table runs in-process through `mjxnav.cli.main` (all of
stdout/stderr captured at the file-descriptor level); a few also run as real
subprocesses.
"""

import json
import re
import shutil

import pytest

import reliability_common as rc
from mjxnav import cli, envs

T = ['--no-progress', '--steps', '320', '--num-envs', '16']  # small, valid
SPRING_UNSTABLE = '''<mujoco><option timestep="0.01"/><worldbody><body>
  <joint type="slide" axis="1 0 0" stiffness="1e6" springref="0.1"/>
  <geom type="sphere" size="0.05" mass="1"/></body></worldbody></mujoco>'''
PAIR = '''<mujoco><worldbody><geom name="floor" type="plane" size="1 1 .1"/>
  <body name="can"><freejoint/><geom name="can" type="cylinder" size="0.1 0.1"/></body>
  <body pos="0 0 1"><freejoint/><geom name="crate" type="box" size=".1 .1 .1"/></body>
  </worldbody></mujoco>'''

# (id, argv with {placeholders}, regex the message must match)
CASES = [
    # Unknown names.
    ('unknown-env', 'train --env nope --out {new}', r"unknown env 'nope'; known: .*probe-constant"),
    ('unknown-env-eval', 'eval --env nope --policy {run}', r"unknown env 'nope'"),
    ('unavailable-env', 'train --env probe-unavailable --out {new}',
     r"registered but not available .*no module mjxnav\.envs\._not_installed"),
    ('unknown-command', 'nope', r"invalid choice: 'nope'"),
    ('unknown-low-policy', 'train-meta --env probe-obs-action --low nope --out {new}',
     r"low-level policy 'nope' is neither a policy name nor a run directory"),
    ('unknown-set-key', 'train --env probe-constant --out {new} --set nope=1',
     r"unknown DQNConfig key 'nope'; valid keys: .*batch_size"),
    ('unknown-env-option', 'train --env turtlebot-tiny --out {new} --env-set nope=1',
     r"unknown Turtlebot option\(s\) nope; valid keys: .*course"),
    ('eval-env-not-key-value', 'train --env probe-constant --out {new} --eval-env-set nope',
     r"--eval-env-set 'nope' is not KEY=VALUE"),
    ('eval-env-unknown-option', 'train --env turtlebot-tiny --out {new} --eval-env-set nope=1',
     r"unknown Turtlebot option\(s\) nope; valid keys: "),
    ('unknown-course', 'train --env turtlebot-tiny --out {new} --env-set course=nope',
     r"unknown course 'nope'; known: "),
    ('unknown-bench-section', 'bench --env probe-constant --sections nope',
     r'unknown bench section\(s\) nope; known: '),
    ('bench-empty-variant', 'bench --env probe-constant --sections train --variant fast',
     r"variant 'fast' changes nothing: give it KEY=VALUE settings"),
    ('bench-variant-unknown-key', 'bench --env probe-constant --sections train --variant fast nope=1',
     r"unknown DQNConfig key 'nope'; valid keys: "),
    ('reproduce-unknown-set-key', 'reproduce --out {new} --set nope=1',
     r"unknown DQNConfig key 'nope'; valid keys: "),
    ('reproduce-meta-low-twice', 'reproduce --out {new} --stages meta --meta-low pi1 pi1',
     r"Preset.meta_low names a stage twice: \('pi1', 'pi1'\)"),
    ('render-no-course', 'render --env probe-constant --out {new}.png',
     r"env 'probe-constant' \(Probe: .*\) lacks a course map, which this command needs"),
    ('bench-no-physics', 'bench --env probe-constant --sections physics',
     r"env 'probe-constant' \(Probe: .*\) lacks physics, which this command needs"),
    ('bench-no-camera', 'bench --env probe-spring --sections render',
     r"env 'probe-spring' \(Probe: .*\) lacks a camera, which this command needs"),
    ('train-continuous', 'train --env hexapod-flat --env-set obs=proprio --out {new} ' + ' '.join(T),
     r"env 'hexapod-flat' has continuous actions .* \(mjxnav train-meta --env hexapod-flat --low \.\.\.\)"),
    ('eval-continuous', 'eval --env hexapod-flat --policy {run}',
     r"env 'hexapod-flat' \(Hexapod .*\) lacks discrete actions, which this command needs"),
    # Out-of-range values.
    ('negative-steps', 'train --env probe-constant --out {new} --steps -5',
     r"argument --steps: must be an integer >= 1, got '-5'"),
    ('zero-steps', 'train --env probe-constant --out {new} --steps 0',
     r"argument --steps: must be an integer >= 1, got '0'"),
    ('zero-envs', 'train --env probe-constant --out {new} --num-envs 0',
     r"argument --num-envs: must be an integer >= 1, got '0'"),
    ('meta-N-zero', 'train-meta --env probe-obs-action --low {run} --out {new} --n-steps 0',
     r"argument --n-steps: must be an integer >= 1, got '0'"),
    ('meta-N-negative', 'train-meta --env probe-obs-action --low {run} --out {new} --n-steps -3',
     r"argument --n-steps: must be an integer >= 1, got '-3'"),
    ('table-N-zero', 'eval-table --env probe-obs-action --low {run} --out {new} --n-steps 0',
     r"argument --n-steps: must be an integer >= 1, got '0'"),
    ('table-sweep-zero', 'eval-table --env probe-obs-action --low {run} --out {new} --sweep-n 4 0',
     r"argument --sweep-n: must be an integer >= 1, got '0'"),
    ('table-layouts-repeat', 'eval-table --env probe-obs-action --low {run} --out {new} --course-seeds 1 1',
     r'--course-seeds repeat: \[1, 1\]'),
    ('negative-course-seed', 'eval --env turtlebot-tiny --env-set course_seed=-1 --policy {run}',
     r'TurtlebotConfig\.course_seed must be an integer >= 0, got -1$'),
    ('eval-zero-episodes', 'eval --env probe-obs-action --policy {run} --episodes 0',
     r"argument --episodes: must be an integer >= 1, got '0'"),
    ('table-unknown-policy', 'eval-table --env probe-obs-action --low {run} --out {new} --policies learned',
     r'unknown policies learned; this table has: reference\d+$'),  # a lone --low: its run's name
    ('table-sweep-no-policy', 'eval-table --env probe-obs-action --low {run} --out {new} --sweep-n 2 --policies pi1',
     r'the N sweep runs only learned, region, sight; --policies names none of them'),
    ('table-zero-episodes', 'eval-table --env probe-obs-action --low {run} --out {new} --episodes 0',
     r"argument --episodes: must be an integer >= 1, got '0'"),
    ('table-layouts-of-no-layouts', 'eval-table --env hexapod-terrain --low fast high --out {new} --course-seeds 1',
     r'unknown hexapod option\(s\) course_seed'),
    ('table-zero-sweep-episodes', 'eval-table --env probe-obs-action --low {run} --out {new} --sweep-episodes 0',
     r"argument --sweep-episodes: must be an integer >= 1, got '0'"),
    ('table-zero-layout-batch', 'eval-table --env probe-obs-action --low {run} --out {new} --layout-batch 0',
     r"argument --layout-batch: must be an integer >= 1, got '0'"),
    ('buffer-below-batch', 'train --env probe-constant --out {new} --set replay_size=10',
     r'replay_size \(10\) is smaller than batch_size \(512\); raise replay_size or lower batch_size'),
    ('buffer-per-env', 'train --env probe-constant --out {new} --num-envs 600 --set replay_size=600 --set batch_size=8 --set burn_in=0',
     r'holds 1 steps per env .* raise replay_size or lower num_envs'),
    ('burn-in-above-buffer', 'train --env probe-constant --out {new} --num-envs 8 --set replay_size=1000 --set batch_size=8',
     r'burn_in \(50000\) exceeds replay_size \(1000\)'),
    ('discount-range', 'train --env probe-constant --out {new} --set discount=2',
     r'DQNConfig\.discount must be a number in \[0, 1\], got 2\.0$'),
    ('lr-nan', 'train --env probe-constant --out {new} --set learning_rate=nan',
     r'DQNConfig\.learning_rate must be a finite number > 0, got nan$'),
    ('epsilon-range', 'train --env probe-constant --out {new} --set epsilon_end=-0.1',
     r'DQNConfig\.epsilon_end must be a number in \[0, 1\], got -0\.1$'),
    ('time-limit', 'train --env probe-constant --out {new} --time-limit 0',
     r"argument --time-limit: must be a finite number > 0, got '0'"),
    ('time-limit-nan', 'train --env probe-constant --out {new} --time-limit nan',
     r"argument --time-limit: must be a finite number > 0, got 'nan'"),
    ('bench-zero-envs', 'bench --env probe-constant --num-envs 8 0',
     r"argument --num-envs: must be an integer >= 1, got '0'"),
    ('render-negative-views', 'render --env turtlebot-tiny --views -2 --out {new}.png',
     r"argument --views: must be an integer >= 0, got '-2'"),
    ('env-option-nan', 'train --env turtlebot-tiny --out {new} --env-set forward_speed=nan',
     r'TurtlebotConfig\.forward_speed must be a finite number > 0, got nan$'),
    ('env-option-nan-hexapod', 'train-meta --env hexapod-flat --low fast high --out {new} --env-set fall_height=nan',
     r'HexapodConfig\.fall_height must be a finite number in \(0, 0\.11\), got nan$'),
    ('env-option-range-dynamic', 'train --env turtlebot-dynamic-tiny --out {new} --env-set speed_max=-1',
     r'DynamicConfig\.speed_max must be a number > 0, got -1$'),
    ('env-option-range', 'train --env probe-pixel-corridor --out {new} --env-set length=0',
     r'PixelCorridorConfig\.length must be an integer >= 1, got 0$'),
    ('env-option-range-mjx', 'train --env probe-spring --out {new} --env-set stiffness=-1',
     r'SpringConfig\.stiffness must be a number >= 0, got -1$'),
    ('env-option-range-durations', 'train --env probe-discount --out {new} --env-set duration=3',
     r'DiscountConfig\.duration must have exactly 2 items, got \(3,\)$'),
    ('wheel-over-its-limit', 'train --env turtlebot-tiny --out {new} --env-set forward_speed=0.3',
     r'ask a wheel for 9.09 rad/s, over its actuator limit of 8.0 rad/s'),
    ('turn-rate-zero', 'train --env turtlebot-tiny --out {new} --env-set turn_rate=0',
     r'TurtlebotConfig\.turn_rate must be a number > 0, got 0$'),
    ('dynamic-pool-no-room', 'train --env turtlebot-dynamic-tiny --out {new} --env-set '
     'layout_pool=0,1 --env-set n_moving=3',
     r"course 'tiny-dynamic' \(seed 0\) has room for 1 obstacles at straight cells two apart, "
     r'not 3; lower n_moving/n_static or use another layout$'),
    # Malformed values.
    ('steps-not-int', 'train --env probe-constant --out {new} --steps abc',
     r"argument --steps: must be an integer >= 1, got 'abc' \(see `mjxnav train --help`\)"),
    ('missing-out', 'train --env probe-constant', r'the following arguments are required: --out'),
    ('set-not-number', 'train --env probe-constant --out {new} --set learning_rate=abc',
     r"bad value for learning_rate: expected a number, got 'abc'"),
    ('set-not-integer', 'train --env probe-constant --out {new} --set num_envs=1.5',
     r"bad value for num_envs: expected an integer, got '1.5'"),
    ('set-integer-word', 'train --env probe-constant --out {new} --set batch_size=abc',
     r"bad value for batch_size: expected an integer, got 'abc'"),
    ('set-integer-inf', 'train --env probe-constant --out {new} --set batch_size=inf',
     r"bad value for batch_size: expected an integer, got 'inf'"),
    ('set-not-bool', 'train --env probe-constant --out {new} --set dueling=maybe',
     r"bad value for dueling: expected true/false, got 'maybe'"),
    ('set-not-choice', 'train --env probe-constant --out {new} --set discount_mode=x',
     r"bad value for discount_mode: expected one of step, smdp"),
    ('set-not-key-value', 'train --env probe-constant --out {new} --set learning_rate',
     r"override 'learning_rate' is not key=value"),
    ('set-bad-tuple', 'train --env probe-constant --out {new} --set mlp_features=a,b',
     r'bad value for mlp_features'),
    ('env-set-not-key-value', 'train --env probe-constant --out {new} --env-set foo',
     r"--env-set 'foo' is not KEY=VALUE"),
    ('env-set-wrong-type', 'train --env turtlebot-tiny --out {new} --env-set width=abc',
     r"Turtlebot option width must be an integer, got 'abc'"),
    ('env-set-bad-choice', 'train --env turtlebot-tiny --out {new} --env-set obs=depth',
     r"Turtlebot option obs must be one of 'rgb', 'gray', 'lidar', got 'depth'"),
    ('env-set-mjx-type', 'train --env probe-spring --out {new} --env-set stiffness=abc',
     r"probe-spring option stiffness must be a number, got 'abc'"),
    ('out-is-a-file', 'train --env probe-constant --out {file} ' + ' '.join(T),
     r"argument --out: '.*a_file' exists and is not a directory; choose another"),
    ('table-out-is-a-file', 'eval-table --env probe-obs-action --low {run} --out {file}',
     r"argument --out: '.*a_file' exists and is not a directory; choose another"),
    ('render-out-format', 'render --env turtlebot-tiny --out {new}.txt',
     r"argument --out: '.*new\.txt' is not a png/pdf/svg/jpg/jpeg file \(the format comes from the extension\)"),
    ('plot-out-format', 'plot {run} --out {new}.csv',
     r"argument --out: '.*new\.csv' is not a png/pdf/svg/jpg/jpeg file"),
    ('bench-json-format', 'bench --env probe-constant --json {new}.txt',
     r"argument --json: '.*new\.txt' is not a json file"),
    ('out-unwritable', 'train --env probe-constant --out /proc/nope/run ' + ' '.join(T),
     r'No such file or directory: /proc/nope'),
    # MJCF files (`mjxnav check-model`).
    ('mjcf-missing', 'check-model {tmp}/nope.xml', r'cannot load MJCF .*nope\.xml: no such file'),
    ('mjcf-directory', 'check-model {tmp}', r'cannot load MJCF .*: a directory, not a file'),
    ('mjcf-syntax', 'check-model {syntax}', r'cannot load MJCF .*syntax\.xml: XML parse error'),
    ('mjcf-bad-element', 'check-model {badattr}', r"cannot load MJCF .*: XML Error: invalid keyword: 'nope'"),
    ('mjcf-mjx-pair', 'check-model {pair}',
     r'MJX cannot simulate this model: .*CYLINDER.*BOX.* collisions not implemented; colliding '
     r'geom pairs: can \(cylinder\) with crate \(box\)\. Use other primitives'),
    ('mjcf-unstable', 'check-model {unstable}',
     r'the MJX state blew up .* at physics step \d+ of 100 .* lower the timestep'),
    ('mjcf-steps', 'check-model {pair} --steps -1', r"argument --steps: must be an integer >= 0, got '-1'"),
    # Checkpoint directories.
    ('ckpt-missing', 'eval --env probe-obs-action --policy {tmp}/nope', r'no checkpoint directory .*nope'),
    ('ckpt-empty', 'eval --env probe-obs-action --policy {empty}', r'holds no finished checkpoint'),
    ('ckpt-a-file', 'eval --env probe-obs-action --policy {file}', r'holds no finished checkpoint'),
    ('ckpt-unfinished', 'eval --env probe-obs-action --policy {unfinished}', r'holds no finished checkpoint'),
    ('ckpt-corrupt', 'eval --env probe-obs-action --policy {corrupt}',
     r'corrupt: no checkpoint reads \(best/\d+: .*params/.* (cut short|corrupt or foreign); '
     r'last/3200: .*\); restore the run directory from a copy, or train the policy again$'),
    ('ckpt-corrupt-meta-resume', 'train --env probe-obs-action --out {corrupt_meta} --resume --no-progress',
     r'corrupt_meta: no checkpoint restores \(last/3200: a file of meta/ is corrupt or foreign; '
     r'last/3040: a file of meta/ is corrupt or foreign\); restore the run directory from a '
     r'copy, or train into a new --out$'),
    ('ckpt-no-state-resume', 'train --env probe-obs-action --out {no_state} --resume --no-progress',
     r'no_state: no checkpoint restores \(last/3200: state/ is missing; last/3040: state/ is '
     r'missing\); restore the run directory'),
    ('ckpt-other-env', 'train --env probe-action-reward --out {run_copy} --resume --no-progress',
     r"was trained on env 'probe-obs-action', not 'probe-action-reward'"),
    ('ckpt-other-actions', 'train --env probe-constant --out {run_copy} --resume --no-progress',
     r'trained on .*probe-obs-action.* and 2 actions; this env has .* and 1 actions'),
    ('ckpt-other-obs', 'eval --env probe-pixel-corridor --policy {run}',
     r'with obs \(1,\) float32 and 2 actions; this env has obs \(12, 16, 3\) uint8'),
    ('ckpt-changed-config', 'train --env probe-obs-action --out {run_copy} --resume --num-envs 8',
     r'cannot resume with changed num_envs \(saved: num_envs=16\)'),
    ('ckpt-no-resume', 'train --env probe-obs-action --out {run_copy} ' + ' '.join(T),
     r'already holds checkpoints; pass resume=True \(--resume\)'),
    ('plot-no-rows', 'plot {cut_metrics} --out {new}/p.png',
     r'cut_metrics: metrics\.jsonl holds no complete row yet'),
    ('ckpt-not-meta', 'eval-table --env probe-obs-action --meta {run} --out {new}',
     r'has no meta_env\.json: is it a `mjxnav train-meta` run\?'),
    ('meta-spec-corrupt', 'eval-table --env probe-obs-action --meta {spec_corrupt} --out {new}',
     r'meta_env\.json is corrupt \(JSONDecodeError\): delete it and run '
     r'`mjxnav train-meta --resume` with the run\'s --low and --n-steps'),
    ('meta-spec-incomplete', 'train-meta --env probe-obs-action --low {run} --out {spec_incomplete} --resume',
     r"meta_env\.json lacks low, n_steps: not a `mjxnav train-meta` run's spec"),
    # Low-level policies that do not fit the env.
    ('low-other-obs', 'train-meta --env probe-pixel-corridor --low {run} --out {new}',
     r'with obs \(1,\) float32 and 2 actions; this env has obs \(12, 16, 3\) uint8'),
    ('low-other-actions', 'eval-table --env probe-constant --low {run} {run} --out {new}',
     r'and 2 actions; this env has obs \(1,\) float32 and 1 actions'),
    ('low-corrupt', 'train-meta --env probe-obs-action --low {corrupt} --out {new}',
     r'corrupt: no checkpoint reads \(best/\d+: .*params/'),
]
SUBPROCESS = ('unknown-env', 'negative-steps', 'ckpt-corrupt', 'mjcf-mjx-pair')


@pytest.fixture(scope='session')
def dirs(reference_run, tmp_path_factory):
  """Placeholders of the table: a finished tiny run and broken copies of it."""
  run = reference_run[0]
  tmp = tmp_path_factory.mktemp('bad')
  d = {'run': run, 'tmp': tmp, 'empty': tmp / 'empty', 'file': tmp / 'a_file'}
  d['empty'].mkdir()
  d['file'].write_text('not a run\n')
  for name, text in (('syntax', '<mujoco><worldbody>'), ('pair', PAIR),
                     ('badattr', '<mujoco><worldbody><geom type="nope"/></worldbody></mujoco>'),
                     ('unstable', SPRING_UNSTABLE)):
    d[name] = tmp / f'{name}.xml'
    d[name].write_text(text)

  def copy(name):
    d[name] = tmp / name
    shutil.copytree(run, d[name])
    return d[name] / 'checkpoints'

  ck = copy('unfinished')  # only an unfinished (temporary) save is left
  shutil.rmtree(ck / 'best')
  for p in sorted((ck / 'last').iterdir())[:-1]:
    shutil.rmtree(p)
  latest = sorted((ck / 'last').iterdir())[-1]
  latest.rename(ck / 'last' / f'{latest.name}.orbax-checkpoint-tmp')
  ck = copy('corrupt')  # every params file overwritten
  for f in ck.glob('*/*/params/**/*'):
    if f.is_file():
      f.write_bytes(b'garbage')
  ck = copy('corrupt_meta')  # every `last` step's meta cut short (a resume finds none)
  for step in (ck / 'last').iterdir():
    (step / 'meta' / 'metadata').write_text('{"trunc')
  ck = copy('no_state')  # every `last` step without its state
  for step in (ck / 'last').iterdir():
    shutil.rmtree(step / 'state')
  d['cut_metrics'] = tmp / 'cut_metrics'  # cut by a crash in its first line
  d['cut_metrics'].mkdir()
  (d['cut_metrics'] / 'metrics.jsonl').write_text('{"env_steps": 10, "train/ret')
  for name, text in (('spec_corrupt', '{"low": ["pi1'), ('spec_incomplete', '{"env": "x"}')):
    d[name] = tmp / name
    d[name].mkdir()
    (d[name] / 'meta_env.json').write_text(text)
  return d


def _argv(template, dirs, tmp_path):
  fill = dict(dirs, new=tmp_path / 'new')
  if '{run_copy}' in template:
    fill['run_copy'] = tmp_path / 'run_copy'
    shutil.copytree(dirs['run'], fill['run_copy'])
  return template.format(**fill).split()


def _check_one_line(cmd, err, pattern):
  lines = err.strip().splitlines()
  assert len(lines) == 1, err
  prefix = f'mjxnav {cmd}: error: ' if cmd != 'nope' else 'mjxnav: error: '
  assert lines[0].startswith(prefix), err
  assert 'Traceback' not in err
  assert re.search(pattern, lines[0]), lines[0]


@pytest.fixture(autouse=True)
def _unavailable_env(monkeypatch):
  monkeypatch.setitem(envs._REGISTRY, 'probe-unavailable', envs.EnvSpec(
      'probe-unavailable', 'mjxnav.envs._not_installed:make', 'an env whose module is missing'))


@pytest.mark.parametrize('case,template,pattern', CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_and_exit_2(case, template, pattern, dirs, tmp_path, capfd):
  argv = _argv(template, dirs, tmp_path)
  code = cli.main(argv)
  out, err = capfd.readouterr()
  assert code == 2, (out, err)
  _check_one_line(argv[0], err, pattern)
  assert not (tmp_path / 'new' / 'metrics.jsonl').exists()  # nothing started


@pytest.mark.parametrize('case', SUBPROCESS)
def test_bad_input_in_a_real_process(case, dirs, tmp_path):
  _, template, pattern = next(c for c in CASES if c[0] == case)
  argv = _argv(template, dirs, tmp_path)
  res = rc.cli(argv)
  assert res.returncode == 2, res.stdout + res.stderr
  _check_one_line(argv[0], res.stderr, pattern)


def test_num_envs_not_divisible_by_devices(tmp_path):
  res = rc.cli(['train', '--env', 'probe-constant', '--out', tmp_path / 'r', '--no-progress',
                '--num-envs', '3', '--steps', '30', '--set', 'iterations_per_chunk=10',
                '--set', 'replay_size=300', '--set', 'burn_in=30', '--set', 'batch_size=8',
                '--set', 'mlp_features=8', '--set', 'hidden=8', '--set', 'eval_episodes=4'],
               XLA_FLAGS='--xla_force_host_platform_device_count=2')
  assert res.returncode == 2, res.stdout + res.stderr
  _check_one_line('train', res.stderr,
                  r'num_envs \(3\) must be divisible by the number of devices \(2\)')


def test_a_meta_run_aborted_in_training_keeps_its_spec(dirs, tmp_path, monkeypatch, capfd):
  """train-meta writes meta_env.json before training: a run aborted mid-way (a second
  Ctrl-C, SIGKILL) can still be evaluated and resumed. An existing spec is left alone
  until training succeeds."""
  from mjxnav import dqn, evaluation

  def abort(*a, **k):
    raise KeyboardInterrupt
  monkeypatch.setattr(dqn, 'train', abort)
  out = tmp_path / 'meta'
  argv = ['train-meta', '--env', 'probe-obs-action', '--low', str(dirs['run']), str(dirs['run']),
          '--n-steps', '3', '--out', str(out), '--no-progress']
  assert cli.main(argv) == 130
  spec = evaluation.read_meta_spec(out)
  assert spec.low == (str(dirs['run']),) * 2 and spec.n_steps == 3
  capfd.readouterr()
  # A resume at another N is refused against the spec, before any training.
  assert cli.main(argv[:-4] + ['2', '--out', str(out), '--resume']) == 2
  _check_one_line('train-meta', capfd.readouterr().err,
                  r'was trained with --low .* --n-steps 3; resume with the same')
  assert evaluation.read_meta_spec(out).n_steps == 3
  # ... and so is one with other env options than the spec's (here, none given).
  spec_path = out / 'meta_env.json'
  spec_path.write_text(json.dumps({**spec.to_json(), 'env_kwargs': {'duration': [2, 1]}}))
  assert cli.main(argv + ['--resume']) == 2
  _check_one_line('train-meta', capfd.readouterr().err,
                  r"was trained with env options \{'duration': \[2, 1\]\} \(--env-set\); "
                  r'resume with the same, not \(none\)$')
