# The compute-scaling study's largest budget (docs/results/scaling/): scaling_900.yaml at 2700 steps (9x the
# study's 300), seeds 0, 1, 2, one model per run. A checkpoint every 300 steps; re-run the same command after an
# interruption and the training resumes. Sizing: ~70-100 min per model on a native-bf16 2-core CPU (bf16 through
# `dtype: auto`), ~2.5-3 h in float32 on the AVX2-only EPYC (resumed across sessions).
#   depth-wm compare --config configs/compare/scaling_2700.yaml --only-seeds 1 --only-variants vanilla
extends: study_cpu.yaml
output_dir: outputs/scaling/steps2700
seeds: [0, 1, 2]
train:
  dataset: field
  config_path: configs/depth_lewm_cpu_study.json
  args: [--log_freq=25, --steps=2700, --save_freq=300]
variants:
  vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
  depth_reg: {args: []}
