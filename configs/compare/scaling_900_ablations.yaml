# depth_reg's two parts at 900 steps (docs/results/scaling/README.md, "Which part of depth_reg"): depth_reg is the
# depth teacher (weight 0.1) *and* RepLinear rank-16 branches on the predictor's MLPs. Its teacher barely moves the
# latent (cos 0.03 with its own frame's teacher latent after 900 steps), so a lead of depth_reg over vanilla may be
# the branches' training dynamics, not depth: capacity_only (RepLinear 16, no teacher) and depth_only (teacher, no
# RepLinear) split it. The same data, recipe, evaluation and 900-step schedule as scaling_900.yaml; vanilla and
# depth_reg here are that config's models (committed in docs/results/scaling/steps900 and steps900_depth_reg), so
# only the ablations need training (~45 min capacity_only, ~55 depth_only, + ~10 of evaluation each, on a 2-core
# AVX2 EPYC in float32; resumable):
#   depth-wm compare --config configs/compare/scaling_900_ablations.yaml --only-seeds 1 --only-variants capacity_only
extends: study_cpu.yaml                     # datasets (shared: outputs/study_cpu/data), evaluate, curves, plan
output_dir: outputs/scaling/steps900_ablations
seeds: [0, 1, 2]
train:
  dataset: field
  config_path: configs/depth_lewm_cpu_study.json
  args: [--log_freq=25, --steps=900, --save_freq=150]
variants:
  vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
  depth_reg: {args: []}
  capacity_only: {args: [--policy.depth_weight=0.0]}       # RepLinear rank 16 only
  depth_only: {args: [--policy.replinear_rank=0]}          # depth teacher 0.1 only
