import time
from mjxnav import evaluation
t = time.time()
rec = evaluation.sweep_n('turtlebot-tiny-compound', ['mjxnav/assets/turtlebot/pi1', 'mjxnav/assets/turtlebot/pi2'],
                         'runs/demo/meta', 'runs/demo_sweep_n', [1, 2, 5, 10], episodes=48)
for r in rec['rows']:
  print(r['n_steps'], r['policy'], round(r['return_mean'], 1), round(100 * r['success_rate'], 1), round(100*r['success_ci95_lo'],1), round(100*r['success_ci95_hi'],1))
print(f'{time.time() - t:.0f} s')
