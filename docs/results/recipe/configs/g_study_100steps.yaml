# Trial G: the demo's question. The study's recipe (configs/depth_lewm_cpu_study.json = trial D) on the study's
# data and seed 0, cut from 300 to 100 steps, so the cosine schedule ends at step 100. The study's checkpoints at
# step 100 of its 300-step schedule scored VO skill 0.30-0.33 at gap 5, level with raw pixels (0.33): does a run
# that ends there do better, and would two such models fit the demo's 20 minutes? Scored as the study scores
# vanilla seed 0 (docs/results/study_cpu/seed0/).
output_dir: outputs/recipe/g_study_100steps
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
  args: [--log_freq=25, --steps=100, --save_freq=50]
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
