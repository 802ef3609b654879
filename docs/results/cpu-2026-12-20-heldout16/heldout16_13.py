import json, time
from mjxnav import evaluation
t = time.time()
A = 'mjxnav/assets/turtlebot/'
r = evaluation.sweep_layouts('turtlebot-compound', [A + 'pi1', A + 'pi2'], A + 'meta_n2',
                             'runs/heldout16_13', [16, 15, 14, 13], single=A + 'single',
                             episodes=128, seed=2, n_steps=1,
                             policies=['learned', 'sight', 'single'])
print('wall', time.time() - t)
