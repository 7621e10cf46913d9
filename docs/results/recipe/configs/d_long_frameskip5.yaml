# Trial D: trial C (batch 128, SIGReg's 1024 projections, 300 steps) with LeWM's frameskip 5: each model frame
# is 0.5 s after the previous one, so a clip of 4 frames spans 1.5 s of motion and consecutive latents must
# differ by what the robot did. Scored at VO gap 1 (the report) and gap 5 (depth-wm eval --vo-gap 5).
output_dir: outputs/recipe/d_long_frameskip5
datasets:
  field_long:    {root: outputs/recipe/data/field_long, repo_id: local/synthetic_field_long}
  field_val:     {root: outputs/recipe/data/field_val, repo_id: local/synthetic_field_val}
  field_heldout: {root: outputs/recipe/data/field_heldout, repo_id: local/synthetic_field_heldout}
train:
  dataset: field_long
  config_path: configs/depth_lewm_cpu.json
  args: [--steps=300, --save_freq=100, --batch_size=128, --log_freq=25, --policy.optimizer_lr=1e-3,
         --policy.frame_cache_mb=4096, --policy.sigreg_num_projections=1024,
         --policy.frameskip=5]
variants:
  vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
curves: {datasets: [field_heldout, field_val], probe_train: field_heldout}
evaluate:
  datasets: [field_long, field_val]
  options:
    metrics: [vo, surprise]
    probe_train: field_long
    surprise: {teleport_min_gap: 20, max_clips: 600}
