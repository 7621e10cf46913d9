# The CPU study: every variant of the seed paper's comparison and its open questions, 3 seeds, both kinds of
# domain shift, on the built-in synthetic domains, with the CPU recipe of docs/results/recipe/
# (configs/depth_lewm_cpu_study.json, trial D: batch 128, SIGReg's 1024 projections, LeWM's frameskip 5,
# lr 1e-3, 300 steps, the decoded-frame cache; 24 long training episodes). The VO probe pairs frames t and t+5
# (one model step) and a teleport jumps at least 60 frames (12 model steps). Not part of CI. Run (resumable:
# re-run after an interruption and finished trainings and evaluations are reused, an interrupted training
# resumes):
#   depth-wm compare --config configs/compare/study_cpu.yaml      (writes outputs/study_cpu/report.md)
#
# Variants (docs/evaluation.md, "Comparing models"): vanilla LeWM; depth_reg (the paper: depth teacher 0.1 + RepLinear
# rank 16); capacity_only (RepLinear 16, no teacher: is it the extra capacity?); depth_only (depth teacher,
# no RepLinear); grayscale_teacher (the same teacher path, weight and rank as depth_reg, fed the frame's own
# grayscale instead of its depth: is it geometry or any extra view?). The frozen-DINOv2 reference is left out:
# no pretrained DINOv2 weights are reachable offline, and its random-weight stand-in (`dinov2_random`, see
# configs/compare/cpu_synthetic.yaml) is a frozen random-feature baseline the untrained row of every VO table already gives.
# Domains: field (in-domain, robolog layout; 30 episodes of 500 frames -> 24 train + 6 field_val),
# field_dusk (appearance shift of field, same geometry), offroad (geometry shift, TartanGround layout).
#
# Sizing (2-core AMD EPYC, seed 0 of this recipe, nothing else running): 17-22 min per model for 300 steps
# (depth_reg 22.3, capacity_only 16.6, depth_only 20.8, grayscale_teacher 22.1), so 15 models = about 5 hours
# of training, plus ~20 min per seed for its curves, evaluation and planning (the 2-core Intel Xeon, seed 1:
# 16-19 min per model; the EPYC of seed 2: 23.1 vanilla / capacity_only, 31.4-31.5 depth_reg / depth_only).
# It will be interrupted: re-run the same command to continue; `--report-only` writes the
# report of the seeds that finished. Where outputs/ does not outlive the machine, collect each finished seed
# (scripts/collect_study.py --config ... outputs/study_cpu docs/results/study_cpu), train the missing ones with
# `--only-seeds K`, and pool them with `--report-only --seeds-from docs/results/study_cpu`.
output_dir: outputs/study_cpu

seeds: [0, 1, 2]                            # each variant trained once per seed (lerobot-train --seed=k)

datasets:
  field:
    root: outputs/study_cpu/data/field
    repo_id: local/synthetic_field
    convert:
      source: synthetic
      image_size: 64
      val_episodes: 6                       # -> outputs/study_cpu/data/field_val
      synthetic: {domain: field, n_episodes: 30, n_frames: 500, image_size: 64, seed: 3}
  field_val:
    root: outputs/study_cpu/data/field_val
    repo_id: local/synthetic_field_val
  field_dusk:                               # appearance shift: field's geometry, other textures / light / sky
    root: outputs/study_cpu/data/field_dusk
    repo_id: local/synthetic_field_dusk
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: field_dusk, n_episodes: 6, n_frames: 200, image_size: 64, seed: 2}
  offroad:                                  # geometry shift: terrain relief, obstacles, camera height / pitch
    root: outputs/study_cpu/data/offroad
    repo_id: local/synthetic_offroad
    convert:
      source: synthetic
      image_size: 64
      synthetic: {domain: offroad, n_episodes: 6, n_frames: 200, image_size: 64, seed: 1}

train:
  dataset: field
  config_path: configs/depth_lewm_cpu_study.json  # the recipe; every variant shares it and these arguments
  args: [--log_freq=25]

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

# Learning curves: every checkpoint through the report's own VO probe (fit on 80 % of field's training episodes,
# scored on field_val), so the curve's last point is the report's number. A probe fit on short episodes of other
# scenes (a field_heldout set of 100-frame episodes, as in docs/results/recipe/) scored below 0 on these 500-frame
# episodes for every model while this probe scores 0.36-0.39 (seed 0): the linear map did not carry over.
curves: {datasets: [field, field_val], probe_train: field, vo_gap: 5}

plan:                                       # closed-loop goal reaching per variant and seed, with the random /
  episodes: 10                              # zero / forward / oracle baselines (eval/plan_metric.py); the
  env: {domain: field, episode_length: 60}  # demo's lighter CEM keeps it near a minute per model
  cem: {cem_samples: 32, cem_elites: 4, cem_iterations: 3}

evaluate:
  # `field` is evaluated so that the VO probe is fit on its training episodes (80 %; the rest are its own
  # held-out rows) and tested on field_val, field_dusk and offroad, which neither model nor probe has seen.
  datasets: [field, field_val, field_dusk, offroad]
  options:
    metrics: [vo, surprise, rollout, geometry]
    probe_train: field
    rollout: {horizons: [10, 20], max_windows: 500}
    surprise: {teleport_min_gap: 60, max_clips: 600}
    vo_gap: 5

paper_table:                                # the paper's Table 1 domains: Aigen-val -> field_val,
  in_domain: [field_val]                    # TartanGround -> each kind of shift separately
  out_of_domain: [field_dusk, offroad]
  baseline: vanilla
  model: depth_reg
