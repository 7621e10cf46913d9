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
  vanilla:                                    # LeWM baseline: no teacher, no RepLinear branches
    args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]
  depth_reg: {args: []}                       # the paper's model: depth teacher 0.1 + RepLinear rank 16
  capacity_only:                              # ablation: RepLinear rank 16 only (is it the extra capacity?)
    args: [--policy.depth_weight=0.0]
  depth_only:                                 # ablation: depth teacher only, plain predictor linears
    args: [--policy.replinear_rank=0]
  grayscale_teacher:                          # control: the same teacher path fed the frame's grayscale
    args: [--policy.aux_teacher=grayscale]    # (is it geometry, or any extra view?)
  dinov2:                                     # frozen pretrained DINOv2 (CLS) + trained LeWM predictor
    args: [--policy.encoder_type=dinov2, --policy.dinov2_path=facebook/dinov2-small,
           --policy.depth_weight=0.0, --policy.replinear_rank=0]

seeds: [0, 1, 2]                              # each variant trained once per seed; aggregate at output_dir

evaluate:
  datasets: [val, tartanground]
  options:
    metrics: [vo, surprise, rollout, geometry]
    probe_train: val                          # probe fit on the val split's training episodes
    rollout: {horizons: [10, 20], max_windows: 2000}
    surprise: {teleport_min_gap: 30, max_clips: 4000}
    batch_size: 256

paper_table:                                  # which datasets play the paper's Table 1 domains
  in_domain: [val]
  out_of_domain: [tartanground]
