# Trial F: the study's recipe (configs/depth_lewm_cpu_study.json = trial D: batch 128, SIGReg's 1024
# projections, frameskip 5, 300 steps) on the study's own data and seed 0, with the learning rate tripled
# (1e-3 -> 3e-3). The held-out rank of every earlier trial climbed roughly linearly with steps after the
# early collapse, and the 30-minute budget caps the steps at ~300: does a larger step climb further in the
# same budget? Scored exactly as the study scores vanilla seed 0 (docs/results/study_cpu/seed0/), so the two
# differ by the learning rate alone.
output_dir: outputs/recipe/f_study_lr3e-3
seeds: [0]
datasets:
  field:
    root: outputs/study_cpu/data/field
    repo_id: local/synthetic_field
    convert:
      source: synthetic
      image_size: 64
      val_episodes: 6
      synthetic: {domain: field, n_episodes: 30, n_frames: 500, image_size: 64, seed: 3}
  field_val: {root: outputs/study_cpu/data/field_val, repo_id: local/synthetic_field_val}
train:
  dataset: field
  config_path: configs/depth_lewm_cpu_study.json
  args: [--log_freq=25, --policy.optimizer_lr=3e-3]
variants:
  vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
curves: {datasets: [field, field_val], probe_train: field, vo_gap: 5}
plan:
  episodes: 10
  env: {domain: field, episode_length: 60}
  cem: {cem_samples: 32, cem_elites: 4, cem_iterations: 3}
evaluate:
  datasets: [field, field_val]
  options:
    metrics: [vo, surprise]
    probe_train: field
    surprise: {teleport_min_gap: 60, max_clips: 600}
    vo_gap: 5
