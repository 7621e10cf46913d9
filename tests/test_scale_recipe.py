"""The 8-GPU recipe (docs/training.md, "Training on several GPUs or machines"): configs/depth_lewm_paper_8gpu.json,
parsed the way `torchrun --nproc_per_node 8 lerobot-train --config_path=...` parses it, is the paper's run
(global batch 128, same optimiser, schedule and SIGReg) split over 8 processes. A dry run on CPU: nothing trains."""

import json
from pathlib import Path

import draccus
import pytest

REPO = Path(__file__).parent.parent
WORLD_SIZE = 8


def _parse(config: str, tmp_path, *args: str):
    from lerobot.configs.train import TrainPipelineConfig

    import lerobot_depth_wm

    lerobot_depth_wm.register()
    cfg = draccus.parse(
        TrainPipelineConfig,
        config_path=str(REPO / "configs" / config),
        args=["--dataset.repo_id=you/field_robot", f"--output_dir={tmp_path / config}", "--policy.device=cpu", *args],
    )
    cfg.validate()
    return cfg


def test_eight_gpu_config_is_the_paper_run_split_over_eight_processes(tmp_path):
    paper = _parse("depth_lewm_paper.json", tmp_path)
    split = _parse("depth_lewm_paper_8gpu.json", tmp_path)
    assert split.batch_size * WORLD_SIZE == paper.batch_size == 128  # the global batch of the paper
    assert split.policy.sigreg_scope == paper.policy.sigreg_scope == "global"  # SIGReg / BatchNorm on those 128
    assert split.policy == paper.policy  # same model, losses, optimiser and schedule (lr 5e-5: same batch)
    assert (split.steps, split.optimizer.lr, split.scheduler.warmup_fraction) == (paper.steps, 5e-5, 0.01)
    assert split.optimizer == paper.optimizer and split.scheduler == paper.scheduler
    on_disk = json.loads((REPO / "configs" / "depth_lewm_paper_8gpu.json").read_text())
    assert {k: v for k, v in on_disk.items() if k != "batch_size"} == {
        k: v for k, v in json.loads((REPO / "configs" / "depth_lewm_paper.json").read_text()).items() if k != "batch_size"
    }


@pytest.mark.parametrize("scope", ["global", "local"])
def test_sigreg_scope_parses_from_the_command_line(tmp_path, scope):
    cfg = _parse("depth_lewm_paper_8gpu.json", tmp_path / scope, f"--policy.sigreg_scope={scope}")
    assert cfg.policy.sigreg_scope == scope


def test_an_unknown_sigreg_scope_is_refused():
    from lerobot_depth_wm import DepthLewmConfig
    from lerobot_depth_wm.common.errors import ConfigError

    with pytest.raises(ConfigError, match=r"`sigreg_scope` must be one of \('global', 'local'\). Got sigreg_scope='per_gpu'"):
        DepthLewmConfig(device="cpu", sigreg_scope="per_gpu")
