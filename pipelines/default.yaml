# default: the README's run (dvc repro): every stage together, aimed at <= 40 minutes on 2 cores.
# data: 16 worlds = 10 train, 2 val, 4 test (the bench needs >= 4 test worlds); 16 expert episodes
# a world, and on the train worlds one perturbed start per recorded state (record_experts
# defaults): 8,440 samples, 6,307 train (3,043 perturbed; 7,994 / 6,099 / 2,962 with grid_margin 0.05); one DAgger round (aggregate defaults:
# 4 episodes a train world, ~1,100 states). Measured with --workers 2 on a quiet 2-core machine:
# gen-worlds 2 s, record-experts 18 s, build-primitives 4 s, render-dataset 36 s, aggregate 45 s.
gen_worlds:
  count: 16
  seed: 0
  test_fraction: 0.25
# the expert keeps 0.3 m more clearance than the code default (grid_margin 0.05): with the label points as
# centres, cubes of the network's smallest half side (0.5 m) are then all safe on 87.8 % of val samples
# instead of 47.7 % (251 of 256 expert episodes still reach their goal, 255 before)
record_experts:
  grid_margin: 0.5
build_primitives:
  k: 100
  n_init: 4
# train, each of the two rounds (round 0 on dataset.h5; the DAgger round on dataset.h5 + dataset-agg-1.h5):
# imitation 15 epochs over all train samples (~6,100, then ~7,200; ~480-730 samples/s), joint 4 epochs of
# 2,048 samples (~75 samples/s, the layer's forward 70 % of a step); cut from 30 / all to fit the budget.
train:
  safety_candidates: 5  # the safety loss on the corridors of the top-5 primitives too (>= bench.top_k)
  imitation:
    epochs: 15
    batch: 64
  joint:
    epochs: 4
    batch: 32
    samples_per_epoch: 2048
bench:
  top_k: 4  # corridors optimised per call (one batched solve); the gate picks the cheapest safe one (val+train worlds, 144 episodes: top-4 reaches the goal as often as top-5)
  fallback_k: 15  # none of them flies: the next 15, top_k at a time, until one flies (joint model at rest: 12 -> 15 of 20 test images)
  # 4 test worlds x 12 episodes x 3 planners (48 each) + a sweep of 4 seeds x 4 worlds (16 a point) x 3 more
  # speeds x 2 planners: 240 episodes, ~2,500 episode-seconds at ~14 s a classical and <= 8 s a learned
  # episode -> ~21 min with --workers 2; the latency calibration ~1 min, the ablation < 1 min.
  episodes_per_world: 12
  sweep_episodes_per_world: 4
