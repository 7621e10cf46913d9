# The seed paper's comparison (Table 1, Figure 3): Aigen-like in-domain logs + TartanGround OOD, the paper's
# model (configs/*_paper.json: ViT-Tiny/14 at 224 px, 100 epochs' worth of steps), a frozen pretrained DINOv2
# reference. GPU-sized. Edit the dataset entries to point at your converted data (local folders or Hub ids).
output_dir: outputs/compare_paper

datasets:
  train:
    root: data/aigen_train                    # e.g. depth-wm convert robolog ... --val-episodes 9
    repo_id: local/aigen_train
  val:
    root: data/aigen_train_val                # 9 held-out episodes (3,587 frames in the paper)
    repo_id: local/aigen_train_val
  tartanground:
    root: data/tartanground                   # depth-wm convert tartanground ... (6 episodes, 15,608 frames)
    repo_id: local/tartanground

train:
  dataset: train
  config_path: configs/depth_lewm_paper.json
  # 100 epochs of ~31K frames at batch 128 is ~24K steps; adjust to your dataset size.
  args: [--steps=24000, --save_freq=4000, --batch_size=128, --num_workers=8, --policy.device=cuda]

variants:
  vanilla:
    args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]
  depth_reg: {args: []}
  dinov2:                                     # frozen pretrained DINOv2 (CLS) + trained LeWM predictor
    args: [--policy.encoder_type=dinov2, --policy.dinov2_path=facebook/dinov2-small,
           --policy.depth_weight=0.0, --policy.replinear_rank=0]
  # ablations (uncomment): RepLinear only / depth only
  # replinear_only: {args: [--policy.depth_weight=0.0]}
  # depth_only: {args: [--policy.replinear_rank=0]}

evaluate:
  datasets: [val, tartanground]
  options:
    metrics: [vo, surprise, rollout, geometry]
    probe_train: val                          # probe fit on the val split's training episodes
    rollout: {horizons: [10, 20], max_windows: 2000}
    surprise: {teleport_min_gap: 30, max_clips: 4000}
    batch_size: 256
