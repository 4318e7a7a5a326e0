# Parameters of the default pipeline (dvc repro). Generated from pipelines/default.yaml with
# 'e2eplan params --preset default --yaml'; every key is explained by 'e2eplan params'.
common:
  pieces: 4
  lam: 5
  limits:
    v_max: 4.0
    a_max: 8.0
    thrust_min: 2.0
    thrust_max: 18.0
    tilt_max_deg: 60.0
  rho: 10.0
  drone_radius: 0.25
  horizon: 8.0
  camera:
    width: 160
    height: 96
    hfov_deg: 90.0
    near: 0.1
    far: 20.0
gen_worlds:
  count: 12
  seed: 0
  width: 50.0
  length: 50.0
  ceiling: 6.0
  edge_band: 4.0
  column_density: 0.025
  ring_density: 0.006
  column_radius:
  - 0.25
  - 0.6
  column_height:
  - 3.0
  - 8.0
  ring_major_radius:
  - 0.9
  - 1.5
  ring_tube_radius:
  - 0.08
  - 0.18
  ring_clearance: 0.3
  min_gap: 1.2
  max_tries: 50
  val_fraction: 0.15
  test_fraction: 0.15
record_experts:
  seed: 0
build_primitives:
  k: 100
  n_init: 10
  max_iter: 300
  tol: 1.0e-06
  seed: 0
  warn_per_primitive: 10
  min_end_distance: 0.001
render_dataset:
  seed: 0

