# Trial I: fewer, longer episodes. The study's recipe (configs/depth_lewm_cpu_study.json = trial D) and seed 0,
# trained on 12 episodes of 1000 frames (the study's 12K frames, other scenes: seed 13) instead of 24 of 500, so
# a batch of 128 holds ~11 clips of each episode instead of ~5: trial H (48 episodes) raised the batch's
# between-episode share, does halving the episodes lower it and make the latent carry more motion? The probe is
# the study's own (fit on 80 % of the study's field training episodes, scored on its field_val), as in trial H.
output_dir: outputs/recipe/i_study_12_long_episodes
seeds: [0]
datasets:
  field12x1000:
    root: outputs/recipe/data/field12x1000
    repo_id: local/synthetic_field12x1000
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: field, n_episodes: 12, n_frames: 1000, image_size: 64, seed: 13}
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
  dataset: field12x1000
  config_path: configs/depth_lewm_cpu_study.json
  args: [--log_freq=25]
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
