# default: the README's run; every stage together within ~15 minutes on 2 cores.
gen_worlds:
  count: 12
  seed: 0
build_primitives:
  k: 100
  n_init: 4
train:
  imitation:
    epochs: 30
    batch: 64
  joint:
    epochs: 3
    batch: 32
    samples_per_epoch: 256
