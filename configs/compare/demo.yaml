# The demo (`depth-wm demo`, the README's first command): vanilla vs depth-regularized LeWM on the built-in
# synthetic domains, sized to finish within ~15 minutes on 2 CPU cores. `field` (robolog layout) is the
# in-domain stand-in for the Aigen field robot; `field_dusk` shifts its appearance only, `offroad` (TartanGround
# layout) mostly its geometry (docs/conversion.md).
# The `quick:` block is merged over the rest by `depth-wm demo --quick` (a ~2-minute smoke run).
output_dir: outputs/demo

datasets:
  field:
    root: outputs/demo/data/field
    repo_id: local/synthetic_field
    convert:
      source: synthetic
      image_size: 64
      val_episodes: 2                     # -> outputs/demo/data/field_val
      synthetic: {domain: field, n_episodes: 10, n_frames: 100, image_size: 64, seed: 0}
  field_val:
    root: outputs/demo/data/field_val
    repo_id: local/synthetic_field_val
  offroad:
    root: outputs/demo/data/offroad
    repo_id: local/synthetic_offroad
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: offroad, n_episodes: 3, n_frames: 100, image_size: 64, seed: 1}
  field_dusk:                             # appearance shift: field's rows, camera and motion at dusk
    root: outputs/demo/data/field_dusk
    repo_id: local/synthetic_field_dusk
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: field_dusk, n_episodes: 3, n_frames: 100, image_size: 64, seed: 2}

train:
  dataset: field
  config_path: configs/depth_lewm_cpu.json   # the CPU model; both variants share it and these arguments
  # A short run needs a larger learning rate than the paper's 5e-5 (100 epochs); both variants get the same.
  args: [--steps=300, --save_freq=300, --batch_size=16, --log_freq=50, --policy.optimizer_lr=1e-3]

variants:
  vanilla:                                   # LeWM baseline: no depth teacher, no RepLinear branches
    args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]
  depth_reg: {args: []}                      # the paper's model: depth 0.1 + RepLinear rank 16

evaluate:
  # `field` (the training episodes) is evaluated too so that the VO probe is fit on its episodes (80 % of
  # them; the rest are its own held-out rows) and tested on field_val and offroad, which neither the world
  # model nor the probe has seen: the paper's "validation MSE".
  datasets: [field, field_val, field_dusk, offroad]
  options:
    metrics: [vo, surprise, rollout, geometry]
    probe_train: field
    rollout: {horizons: [10, 20]}
    surprise: {teleport_min_gap: 20, max_clips: 1000}

# Closed-loop goal reaching in `--env.type=depth_wm_goal` for both variants next to the random, zero and
# oracle baselines (lerobot_depth_wm/eval/plan_metric.py); the table is appended to the report.
# A lighter CEM than the policy's (32 samples x 3 iterations) keeps this stage near a minute on 2 cores.
plan:
  episodes: 10
  env: {domain: field, episode_length: 60}
  cem: {cem_samples: 32, cem_elites: 4, cem_iterations: 3}

quick:
  output_dir: outputs/demo-quick
  datasets:
    field:
      convert:
        synthetic: {domain: field, n_episodes: 5, n_frames: 40, image_size: 64, seed: 0}
    offroad:
      convert:
        synthetic: {domain: offroad, n_episodes: 2, n_frames: 40, image_size: 64, seed: 1}
    field_dusk:
      convert:
        synthetic: {domain: field_dusk, n_episodes: 2, n_frames: 40, image_size: 64, seed: 2}
  train:
    args: [--steps=30, --save_freq=30, --batch_size=8, --log_freq=10, --policy.optimizer_lr=1e-3]
  evaluate:
    options:
      rollout: {horizons: [5, 10]}
      surprise: {teleport_min_gap: 10, max_clips: 200}
  plan:
    episodes: 2
    env: {domain: field, episode_length: 15}
