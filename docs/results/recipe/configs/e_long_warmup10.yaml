# Trial E: trial C with a 10 % warm-up (30 steps instead of 3): every earlier trial collapsed to rank ~4 within
# its first 25 steps, while the learning rate was already at 1e-3; a slower start may keep the initial spread.
output_dir: outputs/recipe/e_long_warmup10
datasets:
  field_long:    {root: outputs/recipe/data/field_long, repo_id: local/synthetic_field_long}
  field_val:     {root: outputs/recipe/data/field_val, repo_id: local/synthetic_field_val}
  field_heldout: {root: outputs/recipe/data/field_heldout, repo_id: local/synthetic_field_heldout}
train:
  dataset: field_long
  config_path: configs/depth_lewm_cpu.json
  args: [--steps=300, --save_freq=100, --batch_size=128, --log_freq=25, --policy.optimizer_lr=1e-3,
         --policy.frame_cache_mb=4096, --policy.sigreg_num_projections=1024,
         --policy.scheduler_warmup_fraction=0.1]
variants:
  vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
curves: {datasets: [field_heldout, field_val], probe_train: field_heldout}
evaluate:
  datasets: [field_long, field_val]
  options:
    metrics: [vo, surprise]
    probe_train: field_long
    surprise: {teleport_min_gap: 20, max_clips: 600}
