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
  count: 16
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
  test_fraction: 0.25
record_experts:
  seed: 0
  episodes_per_world: 16
  resolution: 0.2
  grid_margin: 0.5
  search_margin: 3.0
  box_max_half: 2.0
  goal_push_radius: 2.5
  replan_interval: 1.0
  max_steps: 60
  fallback_retries: 2
  edge_offset: 1.5
  start_height:
  - 1.0
  - 3.0
  verify_samples: 64
  box_tol: 0.02
  limit_tol: 0.05
  continuity_tol: 1.0e-06
  strict_corridor: false
  perturbed_per_state: 1
  perturb_heading_deg: 90.0
  perturb_climb_deg: 20.0
  perturb_yaw_deg: 30.0
  solver:
    weight_cube: 20000.0
    weight_between: 5000.0
    weight_speed: 10000.0
    weight_acc: 10000.0
    weight_thrust: 10000.0
    weight_tilt: 10000.0
    weight_tie: 0.0
    cube_margin: 0.01
    limit_margin: 0.01
    smoothing_cube: 0.01
    smoothing_dyn: 0.01
    limit_samples: 10
    duration_floor: 0.02
    init_speed: 2.0
    init_duration_min: 0.1
    max_iterations: 1000
    memory: 8
    grad_tol: 1.0e-05
    rel_cost_tol: 1.0e-05
    past: 3
    max_linesearch: 40
    check_samples: 32
    feasibility_tol: 0.02
    newton_damping: 1.0e-06
build_primitives:
  k: 100
  n_init: 4
  max_iter: 300
  tol: 1.0e-06
  seed: 0
  warn_per_primitive: 10
  min_end_distance: 0.001
render_dataset:
  renderer: pybullet
  chunk_images: 128
  gzip_level: 4
  shuffle: true
  shard_images: 512
  block_images: 8192
  depth_noise_std: 0.0
  dropout: 0.0
  seed: 0
train:
  network:
    channels:
    - 8
    - 16
    - 32
    - 64
    latent: 256
    state_hidden: 64
    head_hidden: 256
    max_offset: 2.0
    h_min: 0.5
    h_max: 2.0
  imitation:
    epochs: 15
    batch: 64
    lr: 0.002
    samples_per_epoch: 0
  joint:
    epochs: 4
    batch: 32
    lr: 0.0002
    samples_per_epoch: 2048
  weights:
    primitive: 1.0
    center: 1.0
    safety: 5.0
    size: 1.0
    joint_primitive: 1.0
    energy: 0.05
    candidate_safety: 5.0
  unseen: keep
  fov_margin_deg: 0.0
  min_primitive_count: 5
  safety_candidates: 5
  weight_decay: 0.0001
  grad_clip: 10.0
  seed: 0
  eval_batch: 256
  layer_polish_steps: 20
  layer_retry_iterations: 500
sim:
  physics_rate: 240.0
  control_rate: 240.0
  replan_rate: 5.0
  latency: none
  latency_ms: 50.0
  log_rate: 48.0
  time_limit: 60.0
  stall_time: 6.0
  goal_tolerance: 0.5
  look_around_deg: 40.0
  look_after: 1.0
  look_hold: 0.7
  brake_acc: 4.0
  brake_path_tol: 0.05
  seed: 0
  quadrotor:
    mass: 1.0
    inertia:
    - 0.0082
    - 0.0082
    - 0.0149
    arm_length: 0.17
    rotor_thrust_max: 7.0
    drag_to_thrust: 0.016
    motor_time_constant: 0.02
    body_radius: 0.15
  controller:
    kp:
    - 16.0
    - 16.0
    - 25.0
    kv:
    - 7.0
    - 7.0
    - 9.0
    kR:
    - 900.0
    - 900.0
    - 200.0
    kw:
    - 54.0
    - 54.0
    - 25.0
    yaw_rate_max: 3.0
  camera:
    renderer: open3d
    rate: 10.0
    noise_std: 0.0
    dropout: 0.0
  classical:
    resolution: 0.15
    max_range: 10.0
    pixel_stride: 2
    log_odds_hit: 0.85
    log_odds_miss: 0.4
    log_odds_min: -2.0
    log_odds_max: 3.5
    margin: 0.0
    check_dt: 0.05
bench:
  top_k: 4
  fallback_k: 15
  noopt_optimize: true
  max_test_samples: 0
  episodes_per_world: 12
  planners:
  - learned
  - learned-noopt
  - classical
  speed_limits:
  - 2.0
  - 4.0
  - 6.0
  - 8.0
  sweep_episodes_per_world: 4
  sweep_rho: []
  sweep_rho_exponent: 6.0
  open_clearance: 2.0
  latency: fixed
  latency_ms: []
  latency_calls: 200
  sweep_planners:
  - learned
  - classical
  near_miss: -1.0
  leave_tol: 0.02
  time_limit: 0.0
  paths_per_plot: 4
aggregate:
  rounds: 1
  episodes_per_world: 4
  seed: 0
  planner: learned
  replan_stride: 2
  time_limit: 30.0
  latency: fixed
  latency_ms: 50.0

