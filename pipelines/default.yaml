# default: the README's run; every stage together within ~15 minutes on 2 cores.
gen_worlds:
  count: 12
  seed: 0
build_primitives:
  k: 100
  n_init: 4
