# default: the README's run; every stage together within ~15 minutes on 2 cores.
gen_worlds:
  count: 12
  seed: 0
build_primitives:
  k: 100
  n_init: 4
# train: ~4 min imitation + ~3 min joint on a quiet 2-core machine (the joint layer bounds it)
train:
  imitation:
    epochs: 30
    batch: 64
  joint:
    epochs: 2
    batch: 32
    samples_per_epoch: 192
