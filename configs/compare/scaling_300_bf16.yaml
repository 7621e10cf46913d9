# The compute-scaling study's smallest budget in bf16 (docs/results/scaling/): the CPU study's seed 0 (300
# steps, committed in float32 in docs/results/study_cpu/seed0) retrained in bfloat16 autocast, teacher
# included, to hold bf16 against float32 on the same data, seed and probe. Run it on a CPU with AMX or
# AVX512-BF16 (on an AVX2-only CPU bf16 is emulated, several times slower than float32).
#   depth-wm compare --config configs/compare/scaling_300_bf16.yaml
extends: study_cpu.yaml
output_dir: outputs/scaling/steps300_bf16
seeds: [0]
train:
  dataset: field
  config_path: configs/depth_lewm_cpu_study.json
  args: [--log_freq=25, --policy.dtype=bfloat16, --policy.teacher_dtype=bfloat16]
variants:
  vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
  depth_reg: {args: []}
