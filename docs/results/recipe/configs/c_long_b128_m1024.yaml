# Trial C: trial B at LeWM's batch 128 and SIGReg's 1024 projections (the CPU config had 256), 300 steps.
# SIGReg's statistic is n times the characteristic-function error, so batch 128 doubles its pull at the same
# weight 0.09; 1024 directions lower the noise of its gradient.
output_dir: outputs/recipe/c_long_b128_m1024
datasets:
  field_long:    {root: outputs/recipe/data/field_long, repo_id: local/synthetic_field_long}
  field_val:     {root: outputs/recipe/data/field_val, repo_id: local/synthetic_field_val}
  field_heldout: {root: outputs/recipe/data/field_heldout, repo_id: local/synthetic_field_heldout}
train:
  dataset: field_long
  config_path: configs/depth_lewm_cpu.json
  args: [--steps=300, --save_freq=100, --batch_size=128, --log_freq=25, --policy.optimizer_lr=1e-3,
         --policy.frame_cache_mb=4096, --policy.sigreg_num_projections=1024]
variants:
  vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
curves: {datasets: [field_heldout, field_val], probe_train: field_heldout}
evaluate:
  datasets: [field_long, field_val]
  options:
    metrics: [vo, surprise]
    probe_train: field_long
    surprise: {teleport_min_gap: 20, max_clips: 600}
