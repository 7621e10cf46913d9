"""The `plan` metric of `depth-wm compare`: closed-loop goal reaching for every exported variant.

Each variant plans toward goal images in `--env.type=depth_wm_goal` (lerobot_depth_wm/envs/) next to the
random, zero, forward and oracle baselines, on the same episodes (lerobot_depth_wm.envs.closed_loop). Optional
block of a compare config:
    plan:
      episodes: 20                     # per controller
      seed: 1000                       # first episode's seed (lerobot-eval's default)
      baselines: [random, zero, forward, oracle]
      env: {domain: field, episode_length: 60}        # any DepthWMGoalEnv field
      cem: {cem_samples: 64, cem_iterations: 5}       # optional planner overrides (speed)
Writes `<eval dir>/plan/{results.json, report.md}` and appends the table to `<eval dir>/report.md` (the eval
folder of the run, one per seed with `seeds:`).
"""

from __future__ import annotations

import json
from pathlib import Path

from lerobot_depth_wm.envs.closed_loop import BASELINES, evaluate_planning, markdown_table, write_results


def run_plan_metric(config: dict, exports: dict[str, Path], log=print, eval_dir: Path | None = None) -> dict:
    """Run the closed loop for every export and the baselines; returns the plan results.

    `eval_dir` is the evaluation folder the table is added to (default `<output_dir>/eval`; with `seeds:`
    compare passes each seed's own folder).
    """
    spec = config["plan"] if isinstance(config.get("plan"), dict) else {}
    env = dict(spec.get("env", {}))
    if "image_size" not in env and exports:
        env["image_size"] = json.loads((Path(next(iter(exports.values()))) / "config.json").read_text())["image_size"]
    log(f"[compare] closed-loop planning: {list(exports)} + baselines {spec.get('baselines', list(BASELINES))}")
    results = evaluate_planning(
        {name: str(path) for name, path in exports.items()},
        tuple(spec.get("baselines", BASELINES)),
        n_episodes=int(spec.get("episodes", 20)),
        seed=int(spec.get("seed", 1000)),
        env_kwargs=env,
        cem_overrides=spec.get("cem"),
        log=log,
    )
    eval_dir = Path(eval_dir) if eval_dir is not None else Path(config["output_dir"]).absolute() / "eval"
    write_results(results, eval_dir / "plan")
    report = eval_dir / "report.md"
    if report.is_file():
        report.write_text(report.read_text().rstrip("\n") + "\n\n## Closed-loop goal reaching (plan)\n\n" + markdown_table(results))
    return results
