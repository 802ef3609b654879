"""Damaged checkpoints: a file cut short, missing, or replaced by garbage anywhere in a
checkpoint is named in one short line with the run directory, the step and what to do,
never a traceback or a storage spec; `--resume` skips a damaged newer step by itself,
says so in its one `resuming from` line, saves over it, and the run still ends
bit-identical to one never damaged (the replay is saved).
"""

import os
import re
import shutil
import subprocess
import sys

import pytest

import reliability_common as rc
from mjxnav import cli, dqn
from mjxnav.errors import CheckpointError


def _data_files(step_dir, item):
  """The array data files of `item` (params, state) of a checkpoint step."""
  files = [p for p in (step_dir / item).rglob('*') if p.is_file() and p.parent.name == 'd']
  assert files, step_dir / item
  return files


def _cut(files):
  for f in files:
    os.truncate(f, f.stat().st_size // 3)


def _delete(files):
  for f in files:
    f.unlink()


def _garbage(files):
  for f in files:
    f.write_bytes(b'\x00garbage' * (f.stat().st_size // 8 + 1))  # as long, or longer


DAMAGE = {'cut': (_cut, 'cut short'), 'deleted': (_delete, 'missing'),
          'garbage': (_garbage, '(corrupt or foreign|cut short)')}


@pytest.fixture
def run_copy(reference_run, tmp_path):
  out = tmp_path / 'run'
  shutil.copytree(reference_run[0], out)
  return out


@pytest.mark.parametrize('kind', DAMAGE)
def test_resume_skips_a_damaged_newest_step_and_saves_over_it(kind, reference_run, run_copy,
                                                              capfd):
  damage, words = DAMAGE[kind]
  last = run_copy / 'checkpoints' / 'last'
  older, newest = rc.finished_steps(last)
  damage(_data_files(last / str(newest), 'state'))
  assert cli.main(['train', *rc.ARGS, '--out', str(run_copy), '--resume']) == 0
  out, err = capfd.readouterr()
  lines = [line for line in out.splitlines() if 'skipped the damaged' in line]
  assert len(lines) == 1 and not err.strip(), out + err
  assert re.fullmatch(
      rf'resuming from \S+/checkpoints/last/{older} at {older:,} env steps \(skipped the '
      rf'damaged last/{newest}: state/d/[0-9a-f]{{8}}\.\.\. is {words}; a new save replaces '
      r'it\)', lines[0]), lines[0]
  assert rc.finished_steps(last) == [older, newest]
  rc.restore_all(run_copy)  # the step saved over the damaged one reads
  rc.assert_bit_identical(run_copy, reference_run[0])


def _damage_everywhere(run, fn, item='params'):
  for step_dir in (run / 'checkpoints').glob('*/*'):
    fn(step_dir, item)


EVERYWHERE = {  # damage of every step's params (or meta), and the words that name it
    'data-cut-short': (lambda d, i: _cut(_data_files(d, i)),
                       r'params/d/[0-9a-f]{8}\.\.\. is cut short'),
    'data-deleted': (lambda d, i: _delete(_data_files(d, i)),
                     r'params/d/[0-9a-f]{8}\.\.\. is missing'),
    'foreign-manifest': (lambda d, i: (d / i / 'manifest.ocdbt').write_text('{"not": 1}'),
                         r'params/manifest\.ocdbt is corrupt or foreign'),
    'item-deleted': (lambda d, i: shutil.rmtree(d / i), r'params/ is missing'),
    'meta-garbage': (lambda d, i: (d / 'meta' / 'metadata').write_bytes(b'\x89PNG'),
                     r'a file of meta/ is corrupt or foreign'),
}


@pytest.mark.parametrize('what', EVERYWHERE)
def test_a_policy_whose_every_checkpoint_is_damaged_is_one_short_line(what, run_copy):
  damage, words = EVERYWHERE[what]
  _damage_everywhere(run_copy, damage)
  with pytest.raises(CheckpointError) as e:
    dqn.load_policy(run_copy)
  msg = str(e.value)
  assert len(msg) < 400 and '\n' not in msg and 'tensorstore' not in msg.lower(), msg
  assert re.fullmatch(
      rf'{re.escape(str(run_copy))}: no checkpoint reads \(best/\d+: {words}; last/\d+: '
      rf'{words}; last/\d+: {words}\); restore the run directory from a copy, or train the '
      r'policy again', msg), msg


def test_eval_of_an_all_damaged_run_in_a_real_process(run_copy):
  """`eval` and `eval-table` in real processes: one short line, exit 2, and nothing of
  orbax's failed reads at exit (tensorstore reads still in flight when orbax closes
  its event loop used to print `RuntimeError: Event loop is closed` tracebacks)."""
  _damage_everywhere(run_copy, lambda d, i: _cut(_data_files(d, i)))
  for argv in (['eval', '--env', rc.ENV, '--policy', run_copy],
               ['eval-table', '--env', rc.ENV, '--low', run_copy, '--out', run_copy.parent / 't',
                '--episodes', '4', '--no-video']):
    res = rc.cli(argv)
    assert res.returncode == 2, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and len(lines[0]) < 400, res.stderr
    assert re.match(rf'mjxnav {argv[0]}: error: {re.escape(str(run_copy))}: no checkpoint '
                    r'reads \(best/', lines[0]), lines[0]


def test_no_echoes_of_failed_reads_reach_stderr(run_copy):
  """Many failed restores in one process, then exit: stderr stays empty (the echoes
  come late and at random: several restores make one all but certain)."""
  _damage_everywhere(run_copy, lambda d, i: _cut(_data_files(d, i)))
  code = ('import sys\nfrom mjxnav import dqn\nfor _ in range(6):\n  try:\n'
          f'    dqn.load_policy({str(run_copy)!r})\n  except Exception as e:\n'
          '    assert type(e).__name__ == "CheckpointError", e\nprint("done")\n')
  res = subprocess.run([sys.executable, '-c', code], env=rc.cli_env(), capture_output=True,
                       text=True, timeout=300, cwd=rc.ROOT)
  assert res.returncode == 0 and res.stdout.strip() == 'done', res.stdout + res.stderr
  assert res.stderr.strip() == '', res.stderr
