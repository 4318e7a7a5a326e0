# paper: the paper's scale (tens of thousands of expert trajectories, ~100 primitives).
gen_worlds:
  count: 120
  seed: 0
build_primitives:
  k: 100
  n_init: 10
record_experts:
  episodes_per_world: 24
train:
  imitation:
    epochs: 60
  joint:
    epochs: 10
    batch: 64
    samples_per_epoch: 4096
