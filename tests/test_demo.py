"""The demo's README check by hand: a row whose success differs significantly from the
README's, a missing row and a malformed block each say so; rows that agree pass."""

import json

import pytest

from mjxnav.app import demo
from mjxnav.evaluation.stats import rates_agree
from mjxnav.errors import ConfigError

README = """# x
<!-- demo table -->
| policy | reward (all, 95% CI) | success (all, 95% CI) |
|---|---|---|
| meta-policy (learned) | 300.0 ± 20.0 | 80.0% [65.2, 89.5] |
| hand-crafted, by sight | 250.0 ± 20.0 | 60.0% [44.6, 73.7] |
<!-- /demo table -->
"""


def _results(tmp_path, rates):
  path = tmp_path / 'results.json'
  path.write_text(json.dumps({'results': {k: {'success_rate': v, 'episodes': 40}
                                          for k, v in rates.items()}}))
  return path


def test_check_readme_by_hand(tmp_path):
  readme = tmp_path / 'README.md'
  readme.write_text(README)
  assert demo.readme_rows(README) == {'meta-policy (learned)': (80.0, 65.2, 89.5),
                                      'hand-crafted, by sight': (60.0, 44.6, 73.7)}
  # Two samples of 40 episodes: 80% vs 70% differ by 10 points, under 1.96 x 9.6; 60% vs
  # 45% by 15, under 1.96 x 11.0.
  same = _results(tmp_path, {'meta-policy (learned)': 0.70, 'hand-crafted, by sight': 0.45,
                             'pi1 alone': 0.0})
  assert demo.check_readme(readme, same) == []
  # 80% vs 100%: 20 points, over 1.96 x 6.3.
  off = _results(tmp_path, {'meta-policy (learned)': 1.0, 'hand-crafted, by sight': 0.6})
  (problem,) = demo.check_readme(readme, off)
  assert problem == ("meta-policy (learned): 100.0% success here, significantly different "
                     "from the README's 80.0% [65.2, 89.5]")
  # 80% vs 65%: 15 points, under 1.96 x 9.8; vs 55%: 25, over 1.96 x 10.1.
  assert rates_agree(0.8, 0.65, 40) and not rates_agree(0.8, 0.55, 40)
  missing = _results(tmp_path, {'meta-policy (learned)': 0.8})
  assert demo.check_readme(readme, missing) == [
      f"row 'hand-crafted, by sight' of the README is not in {missing}"]
  with pytest.raises(ConfigError, match='no demo table'):
    demo.readme_rows('# nothing here')
