# paper: the paper's scale (tens of thousands of expert trajectories, ~100 primitives).
gen_worlds:
  count: 120
  seed: 0
build_primitives:
  k: 100
  n_init: 10
record_experts:
  episodes_per_world: 24
  grid_margin: 0.5  # as the default preset: labels a 0.5 m cube can follow safely
aggregate:
  episodes_per_world: 4
train:
  safety_candidates: 5
  imitation:
    epochs: 60
  joint:
    epochs: 10
    batch: 64
    samples_per_epoch: 4096
bench:
  # ~18 test worlds x 10 episodes x 3 planners + a sweep of 5 seeds x 3 more speeds x 2 planners:
  # ~11,000 episode-seconds (classical ~14 s, learned <= 8 s an episode on one core) -> ~1.7 h with
  # --workers 2, ~12 min with 16; the ablation adds ~2 min per 5,000 test samples.
  episodes_per_world: 10
  sweep_episodes_per_world: 5
