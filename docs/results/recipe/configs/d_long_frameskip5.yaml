# Trial D: trial B with LeWM's frameskip 5 (each model frame 0.5 s apart; clips span 1.5 s of motion).

output_dir: outputs/recipe/d_long_frameskip5
datasets:
  field_long:    {root: outputs/recipe/data/field_long, repo_id: local/synthetic_field_long}
  field_val:     {root: outputs/recipe/data/field_val, repo_id: local/synthetic_field_val}
  field_heldout: {root: outputs/recipe/data/field_heldout, repo_id: local/synthetic_field_heldout}
train:
  dataset: field_long
  config_path: configs/depth_lewm_cpu.json
  args: [--steps=400, --save_freq=100, --batch_size=64, --log_freq=25, --policy.optimizer_lr=1e-3,
         --policy.frame_cache_mb=4096, --policy.frameskip=5]
variants:
  vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
curves: {datasets: [field_heldout, field_val], probe_train: field_heldout}
evaluate:
  datasets: [field_long, field_val]
  options:
    metrics: [vo, surprise]
    probe_train: field_long
    surprise: {teleport_min_gap: 20, max_clips: 600}
