# default: the README's run; every stage together within ~15 minutes on 2 cores.
gen_worlds:
  count: 12
  seed: 0
build_primitives:
  k: 100
  n_init: 4
# train: imitation 3.8 min (30 epochs, ~480 samples/s) + joint ~3 min (4 epochs over all 2,453 train
# samples at ~73 samples/s, the layer's forward 70 % of a step), measured on a quiet 2-core machine
train:
  imitation:
    epochs: 30
    batch: 64
  joint:
    epochs: 4
    batch: 32
bench:
  # 2 test worlds x 8 episodes x 3 planners + a sweep of 3 seeds x 3 more speeds x 2 planners:
  # ~860 episode-seconds measured from tiny and default-world runs under load (classical ~14 s,
  # learned <= 8 s an episode) -> ~8 min with --workers 2, the ablation (611 samples) < 1 min.
  episodes_per_world: 8
  sweep_episodes_per_world: 3
