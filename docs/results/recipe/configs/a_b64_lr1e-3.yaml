# Trial A: batch 64, lr 1e-3 (the demo's), 600 steps over 120 training episodes, decoded-frame cache on.
output_dir: outputs/recipe/a_b64_lr1e-3
datasets:
  field:         {root: outputs/recipe/data/field, repo_id: local/synthetic_field}
  field_val:     {root: outputs/recipe/data/field_val, repo_id: local/synthetic_field_val}
  field_heldout: {root: outputs/recipe/data/field_heldout, repo_id: local/synthetic_field_heldout}
train:
  dataset: field
  config_path: configs/depth_lewm_cpu.json
  args: [--steps=600, --save_freq=100, --batch_size=64, --log_freq=25, --policy.optimizer_lr=1e-3,
         --policy.frame_cache_mb=4096]
variants:
  vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
curves: {datasets: [field_heldout, field_val], probe_train: field_heldout}
evaluate:
  datasets: [field, field_val]
  options:
    metrics: [vo, surprise]
    probe_train: field
    surprise: {teleport_min_gap: 20, max_clips: 600}
