"""Evaluation suite (seed paper, Table 1 and Figure 3): VO probe, surprise, rollout, cross-domain geometry.

Entry points: `depth-wm eval` (eval/cli.py), `depth-wm compare` (eval/compare.py) and, from Python,
`lerobot_depth_wm.eval.suite.evaluate(policies, datasets, out_dir, options)`.
"""
