"""The application layer: the jobs users run, as typed configs and one function each.

The command line (`mjxnav.cli`), the demo, the reproduction, the notebook and the
experiments call these; nothing below this layer parses strings.

  runs       `LowRun` / `train_low`, `MetaRun` / `train_meta`, `TableRun` / `eval_table`
  tools      draw a course, plot learning curves, evaluate one policy, check a model,
             check that an env can serve a command
  presets    the reproduction's layout sets and learner settings
  reproduce  `mjxnav reproduce`: the whole Turtlebot table, resumable
  demo       `mjxnav demo` / `make demo`
  bench      `mjxnav bench`
"""

from mjxnav.app.runs import (LowRun, MetaRun, TableRun, check_table, eval_table, table_low,
                             train_low, train_meta)
from mjxnav.app.tools import check_env, check_model, evaluate_policy, plot_curves, render_course

__all__ = ['LowRun', 'MetaRun', 'TableRun', 'train_low', 'train_meta', 'eval_table',
           'check_table', 'table_low', 'check_env', 'check_model', 'evaluate_policy',
           'plot_curves', 'render_course']
