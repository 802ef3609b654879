"""`mjxnav reproduce --preset tiny` end to end on the CPU, killed once mid-stage and
resumed: finished stages are skipped, the stage in progress continues from its last
checkpoint, the held-out layouts never reach a training run, and every table is written."""

import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import reliability_common as rc
from mjxnav.app import presets
from mjxnav.app import reproduce
from mjxnav.app.reproduce import STAGES
from mjxnav.dqn import runner
from mjxnav.errors import ConfigError


def _reproduce(out, log):
  return subprocess.Popen([sys.executable, '-m', 'mjxnav.cli', 'reproduce', '--preset', 'tiny',
                           '--out', str(out), '--no-progress'], env=rc.cli_env(),
                          stdout=open(log, 'w'), stderr=subprocess.STDOUT, cwd=rc.ROOT)


def _layout_pools(meta_path: Path):
  meta = json.loads(meta_path.read_text())
  return [set(kw.get('layout_pool') or ()) for kw in
          (meta.get('env_kwargs') or {}, meta.get('eval_env_kwargs') or {})]


@pytest.mark.slow
def test_reproduce_tiny_killed_mid_stage_resumes_and_writes_the_tables(tmp_path):
  out = tmp_path / 'repro'
  proc = _reproduce(out, tmp_path / 'first.log')
  deadline = time.monotonic() + 1500
  last = out / 'pi2' / 'checkpoints' / 'last'
  while time.monotonic() < deadline and proc.poll() is None:
    if last.is_dir() and rc.finished_steps(last):  # pi1 done, pi2 under way
      break
    time.sleep(0.5)
  assert proc.poll() is None, (tmp_path / 'first.log').read_text()[-3000:]
  proc.send_signal(signal.SIGKILL)
  proc.wait()
  done = json.loads((out / 'stages.json').read_text())
  assert list(done) == ['pi1']
  pi1_files = {p: p.stat().st_mtime_ns for p in (out / 'pi1').rglob('*') if p.is_file()}

  second = _reproduce(out, tmp_path / 'second.log')
  assert second.wait(timeout=2400) == 0, (tmp_path / 'second.log').read_text()[-3000:]
  log = (tmp_path / 'second.log').read_text()
  assert 'pi1: done before' in log
  assert f'resuming from {last}/' in log
  done = json.loads((out / 'stages.json').read_text())
  assert list(done) == list(STAGES)
  assert {p: p.stat().st_mtime_ns for p in (out / 'pi1').rglob('*') if p.is_file()} == pi1_files
  # The protocol: three disjoint sets of layouts, the held-out ones in no training run.
  protocol = json.loads((out / 'protocol.json').read_text())
  tiny = presets.PRESETS['tiny']
  assert protocol['heldout_seeds'] == list(tiny.heldout_seeds)
  heldout = set(protocol['heldout_seeds'])
  for stage in ('pi1', 'pi2', 'single', 'meta'):
    # A low-level run records its env options in its checkpoints; the meta-run, whose
    # env is a meta-env, in its meta_env.json.
    metas = ([out / 'meta' / 'meta_env.json'] if stage == 'meta' else
             list((out / stage / 'checkpoints').glob('*/*/meta/metadata')))
    assert metas, stage
    for path in metas:
      train, val = _layout_pools(path)
      assert train == set(tiny.train_seeds) and val == set(tiny.val_seeds), (stage, path)
      assert not (train | val) & heldout
  # Every table: the compound rows on each held-out layout, the N sweep, and each
  # elementary policy alone on held-out layouts of its own courses.
  rows = json.loads((out / 'table' / 'sweep_layouts.json').read_text())
  assert {r['course_seed'] for r in rows} == heldout
  assert {'meta-policy (learned)', 'hand-crafted, by sight', 'low-level policy (compound env.)',
          'pi1 alone', 'pi2 alone'} <= {r['policy'] for r in rows}
  # The meta-policy sequences pi1, pi2 and the single policy (Preset.meta_low): the
  # single policy's row is that third behaviour, played once, not again as 'alone'.
  spec = json.loads((out / 'meta' / 'meta_env.json').read_text())
  assert [Path(d).name for d in spec['low']] == ['pi1', 'pi2', 'single']
  assert not {'compound alone', 'pi3 alone'} & {r['policy'] for r in rows}
  paired = json.loads((out / 'table' / 'sweep_layouts_paired.json').read_text())
  assert 'across_layouts' in paired  # the layouts as the samples
  sweep = json.loads((out / 'table' / 'sweep_n.json').read_text())
  assert {r['n_steps'] for r in sweep} == set(tiny.sweep_n)
  for name in ('pi1', 'pi2'):
    tables = list((out / 'elementary').glob(f'{name}-*/sweep_layouts.json'))
    assert len(tables) == len(reproduce.elementary_envs(tiny, name)), tables
    for t in tables:
      assert {r['policy'] for r in json.loads(t.read_text())} == {f'{name} alone'}
  assert 'stage times:' in log


def test_learner_dqn_and_stage_minutes_are_what_the_stage_runs_under(tmp_path):
  """`reproduce --learner dqn --stage-minutes M`: the stage's run is the paper's DQN
  (replay, target network) at the preset's DQN settings, recorded in its checkpoints, in
  protocol.json and in stages.json; its time budget M ends it (after its first chunk,
  saved, long before its step budget) and stages.json says so; a learner the preset has
  no settings for is one clear error."""
  tiny = presets.PRESETS['tiny']
  done = reproduce.run(str(tmp_path), tiny, stages=['pi1'], learner='dqn', stage_minutes=1e-4,
                       progress=False, log=lambda _: None)
  dqn_tiny = presets.with_learner(tiny, 'dqn').low
  assert done['pi1']['env_steps'] == dqn_tiny.steps_per_chunk < tiny.low_steps
  assert done['pi1']['time_budget_reached'] and done['pi1']['time_budget_min'] == 1e-4
  assert done['pi1']['learner'] == 'dqn'
  assert json.loads((tmp_path / 'stages.json').read_text()) == done
  cfg = runner.saved_config(tmp_path / 'pi1')
  assert cfg.algorithm == 'dqn' and cfg.replay_size == dqn_tiny.replay_size
  assert cfg.target_update_period == dqn_tiny.target_update_period
  assert json.loads((tmp_path / 'protocol.json').read_text())['low_learner'] == 'dqn'
  assert presets.with_learner(tiny, 'pqn') is tiny
  with pytest.raises(ConfigError, match="no 'dqn' settings"):
    presets.with_learner(dataclasses.replace(tiny, name='mine'), 'dqn')


def test_learner_overrides_reach_the_stage_run_and_stages_json(tmp_path):
  """`reproduce --set K=V`: pi1 trains at the preset's settings with K=V (its saved
  config), stages.json records the overrides; an unknown key is one clear error before
  anything trains."""
  tiny = presets.PRESETS['tiny']
  with pytest.raises(ConfigError, match="unknown DQNConfig key 'hiden'"):
    reproduce.run(str(tmp_path / 'bad'), tiny, stages=['pi1'], low_overrides=['hiden=16'],
                  progress=False, log=lambda _: None)
  assert not (tmp_path / 'bad' / 'pi1').exists()
  sets = ['hidden=24', 'compute_dtype=bfloat16']
  done = reproduce.run(str(tmp_path), tiny, stages=['pi1'], stage_minutes=1e-4,
                       low_overrides=sets, meta_overrides=['hidden=8'], progress=False,
                       log=lambda _: None)
  cfg = runner.saved_config(tmp_path / 'pi1')
  assert (cfg.hidden, cfg.compute_dtype) == (24, 'bfloat16')
  assert cfg.conv_features == tiny.low.conv_features and cfg.algorithm == 'pqn'
  assert done['pi1']['overrides'] == sets


def test_a_signal_stops_a_stage_with_its_own_time_budget_unfinished(tmp_path):
  """SIGINT mid-stage, under a time budget not yet reached: the stage saves and the run
  stops as interrupted, and stages.json does not record it as finished (the same
  command resumes it)."""
  import os
  import threading

  metrics = tmp_path / 'pi1' / 'metrics.jsonl'

  def interrupt_after_the_first_chunk():
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and not (metrics.exists() and metrics.read_text()):
      time.sleep(0.05)
    os.kill(os.getpid(), signal.SIGINT)

  threading.Thread(target=interrupt_after_the_first_chunk, daemon=True).start()
  lines = []
  with pytest.raises(KeyboardInterrupt):
    reproduce.run(str(tmp_path), presets.PRESETS['tiny'], stages=['pi1'], stage_minutes=30,
                  progress=False, log=lines.append)
  assert not (tmp_path / 'stages.json').exists()
  assert any('stopped at' in line and 'run again' in line for line in lines)
  assert rc.finished_steps(tmp_path / 'pi1' / 'checkpoints' / 'last')


def test_meta_low_is_what_the_meta_stage_sequences(tmp_path):
  """`reproduce --meta-low`: the meta stage's spec sequences those stages' runs in that
  order (the single policy named 'compound', as in the tables) and the preset's protocol
  (protocol.json's record) holds them; an unknown, repeated or lone stage is one clear
  error before anything is written."""
  tiny = presets.PRESETS['tiny']
  run = reproduce.meta_run(tiny, tmp_path)
  assert run.spec.low == tuple(str(tmp_path / s) for s in ('pi1', 'pi2', 'single'))
  assert run.spec.names == ('pi1', 'pi2', 'compound')
  pair = reproduce.meta_run(dataclasses.replace(tiny, meta_low=('pi2', 'pi1')), tmp_path)
  assert pair.spec.low == (str(tmp_path / 'pi2'), str(tmp_path / 'pi1'))
  assert pair.spec.names == ('pi2', 'pi1')
  for bad in (('pi1', 'pi3'), ('pi1', 'pi1'), ('single',)):
    with pytest.raises(ConfigError, match='meta_low'):
      reproduce.run(str(tmp_path / 'bad'), tiny, stages=['meta'], meta_low=bad,
                    progress=False, log=lambda _: None)
  assert not (tmp_path / 'bad').exists()
  assert presets.PRESETS['gpu'].protocol()['meta_low'] == ['pi1', 'pi2', 'single']
