# tiny: the whole pipeline in under a minute on 2 cores (used by the end-to-end test).
gen_worlds:
  count: 3
  seed: 0
  width: 30.0
  length: 30.0
  column_density: 0.03
  ring_density: 0.006
build_primitives:
  k: 8
  n_init: 2
  warn_per_primitive: 1
record_experts:
  episodes_per_world: 8
aggregate:
  episodes_per_world: 2
  time_limit: 10.0
train:
  network:
    channels: [4, 8, 16, 16]
    latent: 64
    state_hidden: 16
    head_hidden: 64
  imitation:
    epochs: 2
    batch: 32
  joint:
    epochs: 1
    batch: 8
    samples_per_epoch: 8
  min_primitive_count: 0
bench:
  episodes_per_world: 2
  sweep_episodes_per_world: 1
  time_limit: 20.0
  latency_calls: 20
