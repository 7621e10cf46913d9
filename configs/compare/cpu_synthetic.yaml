# CPU-sized comparison on the built-in synthetic domains (minutes on a laptop; numbers are a smoke test,
# not the paper's). `field` (robolog layout) is the in-domain stand-in for Aigen; `field_dusk` shifts its
# appearance only, `offroad` (TartanGround layout) mostly its geometry (docs/conversion.md).
# Run: depth-wm compare --config configs/compare/cpu_synthetic.yaml
output_dir: outputs/compare_cpu

datasets:
  field:
    root: outputs/compare_cpu/data/field
    repo_id: local/synthetic_field
    convert:
      source: synthetic
      image_size: 64
      val_episodes: 2                     # -> outputs/compare_cpu/data/field_val
      synthetic: {domain: field, n_episodes: 8, n_frames: 80, image_size: 64, seed: 0}
  field_val:
    root: outputs/compare_cpu/data/field_val
    repo_id: local/synthetic_field_val
  offroad:
    root: outputs/compare_cpu/data/offroad
    repo_id: local/synthetic_offroad
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: offroad, n_episodes: 3, n_frames: 80, image_size: 64, seed: 1}
  field_dusk:                             # appearance shift: field's rows, camera and motion at dusk
    root: outputs/compare_cpu/data/field_dusk
    repo_id: local/synthetic_field_dusk
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: field_dusk, n_episodes: 3, n_frames: 80, image_size: 64, seed: 2}

train:
  dataset: field
  config_path: configs/depth_lewm_cpu.json   # the CPU model; every variant shares it and these arguments
  args: [--steps=300, --save_freq=300, --batch_size=8, --log_freq=50]

variants:
  vanilla:                                   # LeWM baseline: no depth teacher, no RepLinear branches
    args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]
  depth_reg: {args: []}                      # the paper's model: depth 0.1 + RepLinear rank 16
  dinov2_random:                             # the DINOv2 reference's code path with RANDOM weights (offline
    args: [--policy.encoder_type=dinov2, --policy.depth_weight=0.0, --policy.replinear_rank=0]  # smoke only)
    dinov2_random: {hidden_size: 192, num_hidden_layers: 2, num_attention_heads: 3, intermediate_size: 384,
                    patch_size: 8, image_size: 64}

evaluate:
  datasets: [field_val, field_dusk, offroad]
  options:
    metrics: [vo, surprise, rollout, geometry]
    probe_train: field_val
    rollout: {horizons: [5, 10], max_windows: 500}
    surprise: {teleport_min_gap: 20, max_clips: 1000}
