# The compute-scaling study at 900 steps (docs/results/scaling/): the CPU study's data, evaluation, curves,
# planning and recipe (study_cpu.yaml, configs/depth_lewm_cpu_study.json: batch 128, SIGReg's 1024 directions,
# frameskip 5, lr 1e-3), vanilla and depth_reg, each 900 steps as its own full schedule (warm-up + cosine to
# step 900), 3 seeds so that depth_reg - vanilla has a 3-seed interval, and the supervised ceiling
# (`objective: motion`: the same encoder, data and steps, trained to regress the motion between frames; only its VO
# row is meaningful). scaling_300_bf16.yaml and
# scaling_2700.yaml are the other budgets. Resumable like every compare run: re-run the same command after an
# interruption (a checkpoint every 150 steps). Sizing: ~3x the study's 300-step minutes (2-core AMD EPYC AVX2,
# float32: ~70 min vanilla, ~95 depth_reg; about half that on a native-bf16 CPU, where `dtype: auto` trains
# in bf16).
#   depth-wm compare --config configs/compare/scaling_900.yaml [--only-seeds 0] [--only-variants vanilla]
extends: study_cpu.yaml                     # datasets (shared: outputs/study_cpu/data), evaluate, curves, plan
output_dir: outputs/scaling/steps900
seeds: [0, 1, 2]
train:
  dataset: field
  config_path: configs/depth_lewm_cpu_study.json
  args: [--log_freq=25, --steps=900, --save_freq=150]
variants:
  vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
  depth_reg: {args: []}
  supervised:                               # the ceiling: the same encoder trained on ego-motion itself (the
    args: [--policy.objective=motion, --policy.depth_weight=0.0, --policy.replinear_rank=0]  # action block between frames)
