# The demo (`depth-wm demo`, the README's first command): vanilla vs depth-regularized LeWM on the built-in
# synthetic domains, with the CPU recipe that learns (configs/depth_lewm_cpu_study.json: batch 128, SIGReg's
# 1024 directions, LeWM's frameskip 5, lr 1e-3, 300 steps; docs/results/recipe/). It is the CPU study's seed 0
# (configs/compare/study_cpu.yaml: the same data, recipe and seed) for its two main variants, without the
# learning curves: shorter than the recipe does not learn (100 steps: VO skill 0.28, the untrained twin's).
# `field` (robolog layout) is the in-domain stand-in for the Aigen field robot; `field_dusk` shifts its
# appearance only, `offroad` (TartanGround layout) mostly its geometry (docs/conversion.md).
# Time on 2 CPU cores: docs/results_demo.md (float32 on an AVX2-only CPU, bf16 where the CPU has it).
# The `quick:` block is merged over the rest by `depth-wm demo --quick` (a ~4-minute smoke run that learns nothing).
output_dir: outputs/demo

datasets:
  field:
    root: outputs/demo/data/field
    repo_id: local/synthetic_field
    convert:
      source: synthetic
      image_size: 64
      val_episodes: 6                     # -> outputs/demo/data/field_val
      synthetic: {domain: field, n_episodes: 30, n_frames: 500, image_size: 64, seed: 3}
  field_val:
    root: outputs/demo/data/field_val
    repo_id: local/synthetic_field_val
  field_dusk:                             # appearance shift: field's rows, camera and motion at dusk
    root: outputs/demo/data/field_dusk
    repo_id: local/synthetic_field_dusk
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: field_dusk, n_episodes: 6, n_frames: 200, image_size: 64, seed: 2}
  offroad:                                # geometry shift: terrain relief, obstacles, camera height / pitch
    root: outputs/demo/data/offroad
    repo_id: local/synthetic_offroad
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: offroad, n_episodes: 6, n_frames: 200, image_size: 64, seed: 1}

train:
  dataset: field
  config_path: configs/depth_lewm_cpu_study.json   # the recipe; both variants share it and these arguments
  args: [--log_freq=25, --seed=0]

variants:
  vanilla:                                   # LeWM baseline: no depth teacher, no RepLinear branches
    args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]
  depth_reg: {args: []}                      # the paper's model: depth 0.1 + RepLinear rank 16

evaluate:
  # `field` (the training episodes) is evaluated too so that the VO probe is fit on its episodes (80 % of
  # them; the rest are its own held-out rows) and tested on field_val, field_dusk and offroad, which neither
  # the world model nor the probe has seen. The probe pairs frames t and t+5 (one model step).
  datasets: [field, field_val, field_dusk, offroad]
  options:
    metrics: [vo, surprise, rollout, geometry]
    probe_train: field
    rollout: {horizons: [10, 20], max_windows: 500}
    surprise: {teleport_min_gap: 60, max_clips: 600}
    vo_gap: 5

# Closed-loop goal reaching in `--env.type=depth_wm_goal` for both variants next to the random, zero, forward
# and oracle baselines (lerobot_depth_wm/eval/plan_metric.py); the table is appended to the report.
# A lighter CEM than the policy's (32 samples x 3 iterations) keeps this stage near a minute per model.
plan:
  episodes: 10
  env: {domain: field, episode_length: 60}
  cem: {cem_samples: 32, cem_elites: 4, cem_iterations: 3}

quick:
  output_dir: outputs/demo-quick
  datasets:
    field:
      convert:
        val_episodes: 2
        synthetic: {domain: field, n_episodes: 5, n_frames: 60, image_size: 64, seed: 3}
    offroad:
      convert:
        synthetic: {domain: offroad, n_episodes: 2, n_frames: 60, image_size: 64, seed: 1}
    field_dusk:
      convert:
        synthetic: {domain: field_dusk, n_episodes: 2, n_frames: 60, image_size: 64, seed: 2}
  train:
    args: [--steps=30, --save_freq=30, --batch_size=16, --log_freq=10, --seed=0]
  evaluate:
    options:
      rollout: {horizons: [2, 4], max_windows: 200}
      surprise: {teleport_min_gap: 20, max_clips: 200}
  plan:
    episodes: 2
    env: {domain: field, episode_length: 15}
