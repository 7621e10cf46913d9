"""`depth-wm plan`: closed-loop goal reaching for policies and baselines in one harness.

Every controller drives the same episodes of `depth_wm/GoalReach-v0` (seeds `seed`, `seed + 1`, ...: with
`--seed 1000` these are the episodes `lerobot-eval --env.type=depth_wm_goal --eval.batch_size=1` runs).
A policy sees exactly what lerobot-eval gives it: LeRobot's `preprocess_observation`, the policy's saved
pre/post processors, `select_action` once per step, `reset()` at every episode start. Baselines:
`random` (uniform in the action space), `zero` (stand still), `forward` (straight ahead at 0.7 m/s: what
blind driving along the row achieves), `oracle` (steers on the TRUE goal pose: the upper bound). Per controller: success rate, final position / heading error, steps, and planning time per
step, each with a 95 % episode-bootstrap interval.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from lerobot_depth_wm.envs import GYM_ID
from lerobot_depth_wm.envs.goal_reach import ACTION_HIGH, ACTION_LOW
from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.eval.stats import mean_estimate
from lerobot_depth_wm.common.json_default import json_default
from lerobot_depth_wm.common.safe_write import writing

BASELINES = ("random", "zero", "forward", "oracle")
FORWARD_SPEED = 0.7  # m/s: the middle of the field episodes' 0.5-0.9 m/s
ORACLE_GAIN = 1.5  # 1/s: the oracle commands velocity = gain x (pose error in the base frame), clipped
METRICS = ("success", "final_position_error_m", "final_heading_error_rad", "steps", "plan_ms_per_step")


# ------------------------------------------------------------------------------------------------ controllers
class RandomController:
    """Uniform random actions in the action space."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        pass

    def act(self, observation: dict, info: dict) -> np.ndarray:
        return self.rng.uniform(ACTION_LOW, ACTION_HIGH).astype(np.float32)


class ZeroController:
    """Stand still (a success only when the start already is the goal)."""

    def reset(self) -> None:
        pass

    def act(self, observation: dict, info: dict) -> np.ndarray:
        return np.zeros(3, dtype=np.float32)


class ForwardController:
    """Drive straight ahead at the field robot's typical speed: what reaching a goal ahead costs without looking."""

    def reset(self) -> None:
        pass

    def act(self, observation: dict, info: dict) -> np.ndarray:
        return np.array([FORWARD_SPEED, 0.0, 0.0], dtype=np.float32)


class OracleController:
    """Proportional go-to-pose on the true pose and goal (info), in the base frame, clipped to the limits."""

    def reset(self) -> None:
        pass

    def act(self, observation: dict, info: dict) -> np.ndarray:
        (x, y, yaw), (gx, gy, gyaw) = info["pose"], info["goal_pose"]
        c, s = np.cos(yaw), np.sin(yaw)
        forward, left = c * (gx - x) + s * (gy - y), -s * (gx - x) + c * (gy - y)
        turn = np.arctan2(np.sin(gyaw - yaw), np.cos(gyaw - yaw))
        return np.clip(ORACLE_GAIN * np.array([forward, left, turn]), ACTION_LOW, ACTION_HIGH).astype(np.float32)


class PolicyController:
    """A depth_lewm policy behind its saved processors, fed the way `lerobot-eval` feeds it."""

    def __init__(self, path: str | Path, device: str = "cpu", cem_overrides: dict | None = None):
        from lerobot.policies.factory import make_pre_post_processors

        from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy

        self.policy = DepthLewmPolicy.from_pretrained(str(path)).to(device).eval()
        for key, value in (cem_overrides or {}).items():
            setattr(self.policy.config, key, value)
        self.pre, self.post = make_pre_post_processors(
            self.policy.config, pretrained_path=str(path),
            preprocessor_overrides={"device_processor": {"device": device}},
        )
        self.image_size = self.policy.config.image_size

    def reset(self) -> None:
        self.policy.reset()

    @torch.no_grad()
    def act(self, observation: dict, info: dict) -> np.ndarray:
        from lerobot.envs.utils import preprocess_observation

        batched = {"pixels": {k: v[None] for k, v in observation["pixels"].items()},
                   "agent_pos": observation["agent_pos"][None]}
        batch = preprocess_observation(batched)
        batch["task"] = [""]
        action = self.post(self.policy.select_action(self.pre(batch)))
        return action.cpu().numpy()[0]


# ------------------------------------------------------------------------------------------------ episodes
@dataclass(frozen=True)
class EpisodeResult:
    seed: int
    success: bool
    steps: int
    final_position_error_m: float
    final_heading_error_rad: float
    plan_ms_per_step: float


def make_env(env_kwargs: dict) -> gym.Env:
    """The environment exactly as LeRobot's `create_envs` builds one sub-env (TimeLimit included)."""
    import lerobot_depth_wm.envs  # noqa: F401  (registers GYM_ID)

    return gym.make(GYM_ID, disable_env_checker=True, **env_kwargs)


def run_episodes(controller, env_kwargs: dict, n_episodes: int, seed: int = 1000, desc: str = "plan") -> list[EpisodeResult]:
    """Drive `n_episodes` episodes (seeds seed, seed + 1, ...) with `controller`.

    Episode k seeds the environment and torch's global generator (the CEM planner's sampling noise) with
    seed + k, so its result does not depend on what drew random numbers earlier in the process.
    """
    env = make_env(env_kwargs)
    results = []
    bar = tqdm(total=n_episodes * env_kwargs["max_episode_steps"], desc=desc, unit="step", leave=False)
    try:
        for k in range(n_episodes):
            controller.reset()
            torch.manual_seed(seed + k)
            observation, info = env.reset(seed=seed + k)
            steps, think = 0, 0.0
            done = False
            while not done:
                t = time.perf_counter()
                action = controller.act(observation, info)
                think += time.perf_counter() - t
                observation, _, terminated, truncated, info = env.step(action)
                steps += 1
                done = terminated or truncated
                bar.update()
            bar.update(env_kwargs["max_episode_steps"] - steps)
            results.append(EpisodeResult(seed + k, bool(info["is_success"]), steps, info["position_error_m"],
                                         info["heading_error_rad"], 1000.0 * think / steps))
    finally:
        bar.close()
        env.close()
    return results


def summarise(results: list[EpisodeResult], n_bootstrap: int = 1000) -> dict:
    """Mean of every metric over episodes with a 95 % episode-bootstrap interval."""
    episodes = np.arange(len(results))
    return {m: mean_estimate(np.array([float(getattr(r, m)) for r in results]), episodes,
                             n_bootstrap=n_bootstrap).to_dict() for m in METRICS}


def evaluate_planning(
    policies: dict[str, str | Path],
    baselines: tuple[str, ...] = BASELINES,
    *,
    n_episodes: int = 20,
    seed: int = 1000,
    env_kwargs: dict | None = None,
    device: str = "cpu",
    cem_overrides: dict | None = None,
    log=print,
) -> dict:
    """Run every policy and baseline on the same episodes -> {"settings", "controllers": {name: summary}}."""
    from lerobot_depth_wm.envs.config import DepthWMGoalEnv

    env_kwargs = env_kwargs or {}
    unknown = set(env_kwargs) - {f.name for f in fields(DepthWMGoalEnv)}
    if unknown:
        raise ConfigError(f"plan environment settings {sorted(unknown)} are unknown; allowed: fields of DepthWMGoalEnv.")
    bad = [b for b in baselines if b not in BASELINES]
    if bad:
        raise ConfigError(f"--baselines {bad}: choose from {BASELINES}.")
    env_cfg = DepthWMGoalEnv(**env_kwargs)
    controllers = {}
    for name, path in policies.items():
        controller = PolicyController(path, device, cem_overrides)
        if controller.image_size != env_cfg.image_size:
            raise ConfigError(
                f"policy {name} ({path}) reads {controller.image_size} px frames but the environment renders "
                f"{env_cfg.image_size} px; pass --image-size {controller.image_size}."
            )
        controllers[name] = controller
    controllers.update({b: {"random": lambda: RandomController(seed), "zero": ZeroController,
                            "forward": ForwardController, "oracle": OracleController}[b]() for b in baselines})
    out = {"settings": {"episodes": n_episodes, "seed": seed, "env": asdict(env_cfg) | {"type": env_cfg.type},
                        "cem_overrides": cem_overrides or {}, "device": device},
           "controllers": {}, "episodes": {}}
    for name, controller in controllers.items():
        results = run_episodes(controller, env_cfg.gym_kwargs, n_episodes, seed, desc=f"plan {name}")
        out["controllers"][name] = summarise(results)
        out["episodes"][name] = [asdict(r) for r in results]
        s = out["controllers"][name]
        log(f"[plan] {name}: success {100 * s['success']['value']:.0f} %, final position error "
            f"{s['final_position_error_m']['value']:.2f} m, {s['plan_ms_per_step']['value']:.1f} ms/step")
    return out


def markdown_table(results: dict) -> str:
    """One row per controller: success rate, final errors, steps, planning time (95 % intervals)."""
    def cell(e: dict, scale: float = 1.0, fmt: str = "{:.2f}") -> str:
        return f"{fmt.format(scale * e['value'])} [{fmt.format(scale * e['ci_low'])}, {fmt.format(scale * e['ci_high'])}]"

    lines = ["| controller | success % | final position error (m) | final heading error (rad) | steps | planning ms/step |",
             "|---|---|---|---|---|---|"]
    for name, s in results["controllers"].items():
        lines.append(f"| {name} | {cell(s['success'], 100, '{:.0f}')} | {cell(s['final_position_error_m'])} | "
                     f"{cell(s['final_heading_error_rad'])} | {cell(s['steps'], fmt='{:.1f}')} | "
                     f"{cell(s['plan_ms_per_step'], fmt='{:.1f}')} |")
    st = results["settings"]
    lines.append("")
    lines.append(f"{st['episodes']} episodes (seeds {st['seed']}..{st['seed'] + st['episodes'] - 1}) of "
                 f"`--env.type=depth_wm_goal` ({st['env']['domain']}, {st['env']['image_size']} px, at most "
                 f"{st['env']['episode_length']} steps); success = position error < {st['env']['success_position_m']} m "
                 f"and heading error < {st['env']['success_heading_rad']} rad; 95 % episode-bootstrap intervals.")
    return "\n".join(lines) + "\n"


def write_results(results: dict, out_dir: Path) -> None:
    """results.json and report.md, written into a hidden `.OUT.partial/` and then moved into `out_dir`."""
    out_dir = Path(out_dir)
    stage = out_dir.absolute().parent / f".{out_dir.name}.partial"
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    try:
        (stage / "results.json").write_text(json.dumps(results, indent=2, default=json_default))
        (stage / "report.md").write_text("# Closed-loop goal reaching\n\n" + markdown_table(results))
        out_dir.mkdir(parents=True, exist_ok=True)
        for name in ("results.json", "report.md"):
            os.replace(stage / name, out_dir / name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


# ------------------------------------------------------------------------------------------------ CLI
def configure_plan_parser(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Closed-loop goal reaching in the built-in scenes (the environment `lerobot-eval --env.type=depth_wm_goal` "
        "runs): every policy plans toward the goal image with CEM, next to random, zero, forward and oracle baselines on "
        "the same episodes. Writes results.json and report.md."
    )
    parser.add_argument("--policy", action="append", default=[], metavar="NAME=PATH",
                        help="a depth_lewm pretrained folder (export or checkpoint); repeat for several.")
    parser.add_argument("--baselines", default=",".join(BASELINES), help=f"comma-separated subset of {BASELINES} ('' for none).")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per controller (default 20).")
    parser.add_argument("--seed", type=int, default=1000, help="seed of the first episode (lerobot-eval's default 1000).")
    parser.add_argument("--domain", default="field", choices=["field", "field_dusk", "offroad"], help="scene domain (default field).")
    parser.add_argument("--image-size", type=int, default=None, help="frame size; default: the first policy's (else 64).")
    parser.add_argument("--max-steps", type=int, default=60, help="episode length limit in steps at 10 Hz (default 60).")
    parser.add_argument("--cem-samples", type=int, default=None, help="override the policies' cem_samples (speed).")
    parser.add_argument("--cem-elites", type=int, default=None,
                        help="override the policies' cem_elites (default with --cem-samples: an eighth of the samples).")
    parser.add_argument("--cem-iterations", type=int, default=None, help="override the policies' cem_iterations (speed).")
    parser.add_argument("--device", default="cpu", help="torch device of the policies (default cpu).")
    parser.add_argument("--out", default="outputs/plan", help="output folder (default outputs/plan).")


def run_plan(args: argparse.Namespace) -> int:
    from lerobot_depth_wm.eval.data import parse_source

    policies = {}
    for spec in args.policy:
        source = parse_source(spec)
        if source.is_local:
            policies[source.name] = source.location
        else:
            from lerobot_depth_wm.hub.push_pull import pull_pretrained

            policies[source.name] = str(pull_pretrained(source.location, revision=source.revision))
    baselines = tuple(b.strip() for b in args.baselines.split(",") if b.strip())
    if not policies and not baselines:
        raise ConfigError("Nothing to run: pass --policy NAME=PATH and/or --baselines.")
    image_size = args.image_size
    if image_size is None:
        image_size = json.loads((Path(next(iter(policies.values()))) / "config.json").read_text())["image_size"] if policies else 64
    cem = {k: v for k, v in (("cem_samples", args.cem_samples), ("cem_elites", args.cem_elites),
                             ("cem_iterations", args.cem_iterations)) if v is not None}
    if "cem_samples" in cem and "cem_elites" not in cem:
        cem["cem_elites"] = max(1, cem["cem_samples"] // 8)
    out = Path(args.out)
    with writing(out, what="--out", staging=out.absolute().parent / f".{out.name}.partial"):  # one run per --out
        results = evaluate_planning(
            policies, baselines, n_episodes=args.episodes, seed=args.seed, device=args.device, cem_overrides=cem,
            env_kwargs={"domain": args.domain, "image_size": image_size, "episode_length": args.max_steps},
        )
        write_results(results, out)
    print(markdown_table(results))
    print(f"Wrote {out / 'results.json'} and {out / 'report.md'}")
    return 0
