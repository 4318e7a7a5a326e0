# The default pipeline: `dvc repro` runs every stage; each reads params.yaml (its own section
# by key, plus the common keys it depends on) and writes one artifact.
stages:
  gen_worlds:
    cmd: e2eplan gen-worlds --out worlds.h5 --png worlds.png --workers 2
    deps:
      - e2eplan/world
      - e2eplan/geometry/world.py
      - e2eplan/artifacts.py
      - e2eplan/hashing.py
      - e2eplan/schemas.py
      - e2eplan/outputs.py
    params:
      - gen_worlds
    outs:
      - worlds.h5
    plots:
      - worlds.png:
          cache: false
  record_experts:
    cmd: e2eplan record-experts --worlds worlds.h5 --out experts.h5 --workers 2
    deps:
      - worlds.h5
      - e2eplan/expert
      - e2eplan/opt
      - e2eplan/traj
      - e2eplan/geometry
      - e2eplan/frames.py
    params:
      - common.pieces
      - common.lam
      - common.limits
      - common.rho
      - common.drone_radius
      - common.horizon
      - record_experts
    outs:
      - experts.h5
  build_primitives:
    cmd: e2eplan build-primitives --experts experts.h5 --out primitives.h5 --png primitives.png
    deps:
      - experts.h5
      - e2eplan/primitives
      - e2eplan/frames.py
    params:
      - common.pieces
      - common.lam
      - common.horizon
      - build_primitives
    outs:
      - primitives.h5
    plots:
      - primitives.png:
          cache: false
  render_dataset:
    cmd: e2eplan render-dataset --worlds worlds.h5 --experts experts.h5 --primitives primitives.h5 --out dataset.h5 --png dataset.png --workers 2
    deps:
      - worlds.h5
      - experts.h5
      - primitives.h5
      - e2eplan/render
      - e2eplan/frames.py
      - e2eplan/geometry
    params:
      - common.camera
      - common.pieces
      - common.lam
      - common.horizon
      - render_dataset
    outs:
      - dataset.h5
    plots:
      - dataset.png:
          cache: false
  train_imitation_0:
    cmd: e2eplan train --dataset dataset.h5 --primitives primitives.h5 --worlds worlds.h5 --mode imitation --out model-imitation-0.h5 --live train_imitation_0 --png train_imitation_0.png
    deps:
      - dataset.h5
      - primitives.h5
      - worlds.h5
      - e2eplan/model
      - e2eplan/train
      - e2eplan/opt
      - e2eplan/geometry
    params:
      - common.pieces
      - common.lam
      - common.limits
      - common.rho
      - common.drone_radius
      - common.horizon
      - common.camera
      - train.network
      - train.imitation
      - train.weights
      - train.unseen
      - train.fov_margin_deg
      - train.min_primitive_count
      - train.weight_decay
      - train.grad_clip
      - train.seed
      - train.eval_batch
    outs:
      - model-imitation-0.h5
    metrics:
      - train_imitation_0/metrics.json:
          cache: false
    plots:
      - train_imitation_0/plots/metrics:
          x: step
          cache: false
      - train_imitation_0.png:
          cache: false
  train_joint_0:
    cmd: e2eplan train --dataset dataset.h5 --primitives primitives.h5 --worlds worlds.h5 --mode joint --init model-imitation-0.h5 --out model-0.h5 --live train_joint_0 --png train_joint_0.png
    deps:
      - dataset.h5
      - primitives.h5
      - worlds.h5
      - model-imitation-0.h5
      - e2eplan/model
      - e2eplan/train
      - e2eplan/opt
      - e2eplan/geometry
      - e2eplan/traj
    params:
      - common.pieces
      - common.lam
      - common.limits
      - common.rho
      - common.drone_radius
      - common.horizon
      - common.camera
      - train.joint
      - train.weights
      - train.unseen
      - train.fov_margin_deg
      - train.min_primitive_count
      - train.weight_decay
      - train.grad_clip
      - train.seed
      - train.eval_batch
      - train.layer_polish_steps
      - train.layer_retry_iterations
    outs:
      - model-0.h5
    metrics:
      - train_joint_0/metrics.json:
          cache: false
    plots:
      - train_joint_0/plots/metrics:
          x: step
          cache: false
      - train_joint_0.png:
          cache: false
  # DAgger (issue 19): round r flies round r-1's joint model on the train worlds (aggregate_r) and
  # retrains both modes from scratch on the union of dataset.h5 and every aggregated set so far.
  # The rounds are unrolled here, aggregate.rounds of them (tests/test_dvc_clean.py holds the
  # two equal): round 0 writes model-imitation-0.h5 / model-0.h5, the last round model-imitation.h5 /
  # model.h5 (what bench reads); for a second round copy aggregate_1 and the two train stages of
  # the last round with the numbers moved on.
  aggregate_1:
    cmd: e2eplan aggregate --worlds worlds.h5 --model model-0.h5 --primitives primitives.h5 --round 1 --out dataset-agg-1.h5 --workers 2 --quiet
    deps:
      - worlds.h5
      - primitives.h5
      - model-0.h5
      - e2eplan/aggregate
      - e2eplan/sim
      - e2eplan/expert
      - e2eplan/render
      - e2eplan/model
      - e2eplan/primitives
      - e2eplan/train
      - e2eplan/opt
      - e2eplan/geometry
      - e2eplan/traj
      - e2eplan/frames.py
    params:
      - common
      - record_experts
      - render_dataset
      - sim
      - bench.top_k
      - bench.fallback_k
      - bench.noopt_optimize
      - aggregate
    outs:
      - dataset-agg-1.h5
  train_imitation:
    cmd: e2eplan train --dataset dataset.h5 --dataset dataset-agg-1.h5 --primitives primitives.h5 --worlds worlds.h5 --mode imitation --out model-imitation.h5 --live train_imitation --png train_imitation.png
    deps:
      - dataset.h5
      - dataset-agg-1.h5
      - primitives.h5
      - worlds.h5
      - e2eplan/model
      - e2eplan/train
      - e2eplan/opt
      - e2eplan/geometry
    params:
      - common.pieces
      - common.lam
      - common.limits
      - common.rho
      - common.drone_radius
      - common.horizon
      - common.camera
      - train.network
      - train.imitation
      - train.weights
      - train.unseen
      - train.fov_margin_deg
      - train.min_primitive_count
      - train.weight_decay
      - train.grad_clip
      - train.seed
      - train.eval_batch
    outs:
      - model-imitation.h5
    metrics:
      - train_imitation/metrics.json:
          cache: false
    plots:
      - train_imitation/plots/metrics:
          x: step
          cache: false
      - train_imitation.png:
          cache: false
  train_joint:
    cmd: e2eplan train --dataset dataset.h5 --dataset dataset-agg-1.h5 --primitives primitives.h5 --worlds worlds.h5 --mode joint --init model-imitation.h5 --out model.h5 --live train_joint --png train_joint.png
    deps:
      - dataset.h5
      - dataset-agg-1.h5
      - primitives.h5
      - worlds.h5
      - model-imitation.h5
      - e2eplan/model
      - e2eplan/train
      - e2eplan/opt
      - e2eplan/geometry
      - e2eplan/traj
    params:
      - common.pieces
      - common.lam
      - common.limits
      - common.rho
      - common.drone_radius
      - common.horizon
      - common.camera
      - train.joint
      - train.weights
      - train.unseen
      - train.fov_margin_deg
      - train.min_primitive_count
      - train.weight_decay
      - train.grad_clip
      - train.seed
      - train.eval_batch
      - train.layer_polish_steps
      - train.layer_retry_iterations
    outs:
      - model.h5
    metrics:
      - train_joint/metrics.json:
          cache: false
    plots:
      - train_joint/plots/metrics:
          x: step
          cache: false
      - train_joint.png:
          cache: false
  bench:
    cmd: e2eplan bench --worlds worlds.h5 --dataset dataset.h5 --primitives primitives.h5 --model model.h5 --baseline model-imitation.h5 --out bench --workers 2 --quiet
    deps:
      - worlds.h5
      - dataset.h5
      - primitives.h5
      - model.h5
      - model-imitation.h5
      - e2eplan/bench
      - e2eplan/sim
      - e2eplan/model
      - e2eplan/opt
      - e2eplan/expert
      - e2eplan/render
      - e2eplan/geometry
      - e2eplan/traj
      - e2eplan/frames.py
    params:
      - common
      - record_experts
      - sim
      - bench
    outs:
      - bench/predictions.h5
      - bench/rollouts.h5
      - bench/report.md:
          cache: false
    metrics:
      - bench/metrics.json:
          cache: false
    plots:
      - bench/paths.png:
          cache: false
      - bench/latency.png:
          cache: false
      - bench/speed.png:
          cache: false
