# default: the README's run; every stage together within ~15 minutes on 2 cores.
gen_worlds:
  count: 12
  seed: 0
