"""The README's quickstart runs as written: its five commands (convert, train, export, push, eval), read from
the README itself, run one after the other in a fresh folder, against a Hub on 127.0.0.1. Only test-size flags
are appended (2 training steps, fewer bootstrap resamples, no plots); the optional flags shown in [brackets]
are left out."""

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

pytest_plugins = ["hub_fixtures"]

REPO = Path(__file__).resolve().parents[1]
TEST_SIZE = {  # appended to each step's command
    "lerobot-train": ["--steps=2", "--batch_size=2", "--save_freq=2", "--log_freq=1", "--num_workers=0"],
    "eval": ["--bootstrap", "20", "--no-plots", "--horizons", "2"],
}


def quickstart_commands(readme: Path) -> list[str]:
    """The command lines of the bash block under `## Quickstart` (continuations joined, comments dropped)."""
    section = readme.read_text().split("## Quickstart", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    lines = [line for line in block.replace("\\\n", " ").splitlines() if line.strip() and not line.lstrip().startswith("#")]
    return [re.sub(r"\s*\[[^\]]*\]", "", line).strip() for line in lines]  # optional [--flags] left out


def test_the_quickstart_has_the_five_steps():
    commands = quickstart_commands(REPO / "README.md")
    assert [c.split()[:2] for c in commands] == [
        ["depth-wm", "convert"], ["lerobot-train", "--config_path=configs/depth_lewm_cpu.json"],
        ["depth-wm", "export"], ["depth-wm", "push"], ["depth-wm", "eval"],
    ]


@pytest.mark.slow
def test_the_readme_quickstart_runs_as_written(local_hub, tmp_path):
    bin_dir = Path(sys.executable).parent  # depth-wm and lerobot-train of this environment
    (tmp_path / "configs").symlink_to(REPO / "configs")  # the quickstart runs from a checkout's root
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}"}
    for command in quickstart_commands(REPO / "README.md"):
        argv = shlex.split(command)
        argv += TEST_SIZE.get(argv[0], []) + TEST_SIZE.get(argv[1], [])
        proc = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, f"{command}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"

    assert (tmp_path / "data" / "field_val" / "meta" / "info.json").is_file()  # 1 episode held out
    assert (tmp_path / "outputs" / "depth_lewm" / "checkpoints" / "000002" / "pretrained_model").is_dir()
    assert (tmp_path / "outputs" / "depth_lewm_merged" / "model.safetensors").is_file()
    pushed = local_hub.server.state.get_repo("model", "you/depth-lewm-field")
    assert "model.safetensors" in pushed.resolve("main").files
    results = json.loads((tmp_path / "outputs" / "eval" / "results.json").read_text())
    assert set(results["models"]) == {"depth_reg", "hub_model"} and set(results["datasets"]) == {"field", "field_val"}
    assert results["models"]["hub_model"]["commit"] == pushed.branches["main"]  # evaluated from the Hub
