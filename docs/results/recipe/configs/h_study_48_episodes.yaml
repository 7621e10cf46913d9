# Trial H: twice the training data. The study's recipe (configs/depth_lewm_cpu_study.json = trial D) and seed 0,
# trained on 48 episodes of 500 frames (24K distinct frames, other scenes: seed 11) instead of the study's 24
# (12K). The study's latents use ~8.5 directions on the episodes they trained on and ~6 on unseen ones: does
# more data widen the unseen-episode latent in the same 300 steps (1.6 epochs instead of 3.2)? The probe is the
# study's own (fit on 80 % of the study's `field` training episodes, scored on its field_val), so this trial
# and the study's vanilla seed 0 differ by the model's training data alone.
output_dir: outputs/recipe/h_study_48_episodes
seeds: [0]
datasets:
  field48:
    root: outputs/recipe/data/field48
    repo_id: local/synthetic_field48
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: field, n_episodes: 48, n_frames: 500, image_size: 64, seed: 11}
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
  dataset: field48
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
