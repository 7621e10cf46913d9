# The FIRST CPU study, kept so that its results (docs/results/study_cpu/, the README's "batch 8" finding:
# every model collapsed) can be reproduced; configs/compare/study_cpu.yaml is the study with the recipe.
# Every variant of the seed paper's comparison and its open questions, 3 seeds, both kinds of domain shift,
# on the built-in synthetic domains. Not part of CI. Run:
#   depth-wm compare --config configs/compare/study_cpu_batch8.yaml (writes outputs/study_cpu_batch8/report.md)
#
# Variants (docs/evaluation.md, "Comparing models"): vanilla LeWM; depth_reg (the paper: depth teacher 0.1 + RepLinear
# rank 16); capacity_only (RepLinear 16, no teacher: is it the extra capacity?); depth_only (depth teacher,
# no RepLinear); grayscale_teacher (the same teacher path, weight and rank as depth_reg, fed the frame's own
# grayscale instead of its depth: is it geometry or any extra view?); dinov2_random (the frozen-DINOv2
# reference's code path with RANDOM weights, since no pretrained weights are reachable offline: it is a
# frozen random-feature baseline, NOT the paper's DINOv2 number).
# Domains: field (in-domain, robolog layout; 10 episodes -> 8 train + 2 field_val), field_dusk (appearance
# shift of field, same geometry), offroad (geometry shift, TartanGround layout).
#
# Sizing (measured 2026-12-16 on the 2-core Xeon; CPU model configs/depth_lewm_cpu.json at 64 px):
#   s/step, unloaded (the demo's README timings, batch 16): vanilla 0.72, depth_reg 0.88. Measured here at
#   batch 16 and batch 8 for depth_reg under a load average of ~7 on 2 cores: 2.6 and 1.5 s/step, so batch 8
#   costs ~0.55 of batch 16 -> unloaded batch 8: vanilla ~0.40, depth_reg / depth_only / grayscale ~0.48,
#   capacity_only ~0.42, dinov2_random ~0.35 (no encoder backward); mean ~0.44 s/step.
#   train: 18 runs (6 variants x 3 seeds) x (15 s start-up + 350 steps x 0.44 s) = 18 x 169 s = 51 min
#   eval:  per seed 6 models x ~36 s (1,600 frames on 4 datasets, the demo's 22 ms/frame/model, with the
#          two surprise perturbations) + the VO sanity encodings (2 untrained twins, 1 frozen CLS view, ~1
#          model's worth) = ~4.2 min, x 3 seeds = ~13 min;  render + convert: ~1 min.
#   => about 65 minutes on an otherwise idle machine (the issue's ceiling is 90). On a shared, loaded machine
#   it scales with the load (~3x at a load average of 7). 350 steps at batch 8 is more optimizer steps than
#   the demo's 300 (at batch 16, so fewer clips: 2,800 vs 4,800); that is what 18 training runs in about an
#   hour allow. For a ~55-minute run use --steps=300 (the demo's step count).
output_dir: outputs/study_cpu_batch8

seeds: [0, 1, 2]                            # each variant trained once per seed (lerobot-train --seed=k)

datasets:
  field:
    root: outputs/study_cpu_batch8/data/field
    repo_id: local/synthetic_field
    convert:
      source: synthetic
      image_size: 64
      val_episodes: 2                       # -> outputs/study_cpu_batch8/data/field_val
      synthetic: {domain: field, n_episodes: 10, n_frames: 100, image_size: 64, seed: 0}
  field_val:
    root: outputs/study_cpu_batch8/data/field_val
    repo_id: local/synthetic_field_val
  field_dusk:                               # appearance shift: field's geometry, other textures / light / sky
    root: outputs/study_cpu_batch8/data/field_dusk
    repo_id: local/synthetic_field_dusk
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: field_dusk, n_episodes: 3, n_frames: 100, image_size: 64, seed: 2}
  offroad:                                  # geometry shift: terrain relief, obstacles, camera height / pitch
    root: outputs/study_cpu_batch8/data/offroad
    repo_id: local/synthetic_offroad
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: offroad, n_episodes: 3, n_frames: 100, image_size: 64, seed: 1}

train:
  dataset: field
  config_path: configs/depth_lewm_cpu.json  # the CPU model; every variant shares it and these arguments
  # The demo's learning rate (a short run needs more than the paper's 5e-5); every variant gets the same.
  args: [--steps=350, --save_freq=350, --batch_size=8, --log_freq=50, --policy.optimizer_lr=1e-3]

variants:
  vanilla:                                  # LeWM baseline: no teacher, no RepLinear branches
    args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]
  depth_reg: {args: []}                     # the paper's model: depth teacher 0.1 + RepLinear rank 16
  capacity_only:                            # RepLinear rank 16 only: the extra training-time capacity
    args: [--policy.depth_weight=0.0]
  depth_only:                               # depth teacher 0.1 only, plain predictor linears
    args: [--policy.replinear_rank=0]
  grayscale_teacher:                        # non-geometric control: depth_reg with the frame's grayscale as teacher
    args: [--policy.aux_teacher=grayscale]
  dinov2_random:                            # frozen DINOv2 code path, RANDOM weights (offline stand-in)
    args: [--policy.encoder_type=dinov2, --policy.depth_weight=0.0, --policy.replinear_rank=0]
    dinov2_random: {hidden_size: 192, num_hidden_layers: 2, num_attention_heads: 3, intermediate_size: 384,
                    patch_size: 8, image_size: 64}

evaluate:
  # `field` is evaluated so that the VO probe is fit on its training episodes (80 %; the rest are its own
  # held-out rows) and tested on field_val, field_dusk and offroad, which neither model nor probe has seen.
  datasets: [field, field_val, field_dusk, offroad]
  options:
    metrics: [vo, surprise, rollout, geometry]
    probe_train: field
    rollout: {horizons: [10, 20], max_windows: 500}
    surprise: {teleport_min_gap: 20, max_clips: 600}

paper_table:                                # the paper's Table 1 domains: Aigen-val -> field_val,
  in_domain: [field_val]                    # TartanGround -> each kind of shift separately
  out_of_domain: [field_dusk, offroad]
  baseline: vanilla
  model: depth_reg
