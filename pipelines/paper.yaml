# paper: the paper's scale (tens of thousands of expert trajectories, ~100 primitives).
gen_worlds:
  count: 120
  seed: 0
