# A richer depth teacher (docs/results/scaling/README.md, "What the depth teacher holds"): clipped at the paper's
# 1 m, the teacher's latent carries VO skill 0.09 on these scenes (below raw pixels' 0.33); clipped at 10 m, 0.21.
# depth_reg_10m is depth_reg with the depth clipped at 10 m instead of 1 m, 300 steps, seed 0. vanilla and
# depth_reg here are the CPU study's 300-step models of seed 0 (the same data, recipe, seed and evaluation; a
# clean-clone demo retrained them bit for bit), committed in docs/results/study_cpu/seed0, so only the new one
# needs training (~20 min + ~10 of evaluation on a 2-core AVX2 EPYC in float32; resumable):
#   depth-wm compare --config configs/compare/depth_cutoff_10m.yaml --only-variants depth_reg_10m
extends: study_cpu.yaml
output_dir: outputs/scaling/depth_cutoff_10m
seeds: [0]
variants:
  vanilla: {args: [--policy.depth_weight=0.0, --policy.replinear_rank=0]}
  depth_reg: {args: []}                     # the paper's teacher: depth clipped at 1 m
  depth_reg_10m: {args: [--policy.depth_cutoff_m=10]}
