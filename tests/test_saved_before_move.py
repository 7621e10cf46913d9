"""A checkpoint and an export saved by 0.1.0 before its modules moved into role folders (tests/data/
checkpoint_0_1_0/, written by make.py there) still load with today's code and give the outputs they gave then."""

from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

SAVED = Path(__file__).parent / "data" / "checkpoint_0_1_0"


@pytest.fixture(scope="module")
def reference() -> dict:
    return load_file(str(SAVED / "reference.safetensors"))


def _outputs(policy, ref: dict) -> tuple[torch.Tensor, torch.Tensor]:
    policy.eval()
    with torch.no_grad():
        z = policy.encode(ref["frames"])  # (3, 4, D)
        return z, policy.predict(z[:, :3], ref["blocks"])  # (3, 3, D)


def test_a_training_checkpoint_saved_before_the_move_loads_strictly_and_predicts_as_then(reference):
    from lerobot_depth_wm import DepthLewmPolicy

    policy = DepthLewmPolicy.from_pretrained(SAVED / "checkpoint")
    assert policy.config.replinear_rank == 4  # the training-time branches came back
    z, prediction = _outputs(policy, reference)
    torch.testing.assert_close(z, reference["latents"], rtol=0, atol=1e-6)
    torch.testing.assert_close(prediction, reference["prediction"], rtol=0, atol=1e-6)


def test_an_export_saved_before_the_move_loads_with_its_processors_and_predicts_as_the_checkpoint(reference):
    from lerobot.processor import PolicyProcessorPipeline

    from lerobot_depth_wm import DepthLewmPolicy

    merged = DepthLewmPolicy.from_pretrained(SAVED / "export")
    assert merged.config.replinear_rank == 0
    assert not [k for k in merged.state_dict() if "branch" in k]
    z, prediction = _outputs(merged, reference)
    torch.testing.assert_close(z, reference["latents"], rtol=0, atol=1e-6)
    torch.testing.assert_close(prediction, reference["prediction"], rtol=1e-4, atol=1e-5)  # merged: fp32 reassociation
    for name in ("policy_preprocessor.json", "policy_postprocessor.json"):
        pipeline = PolicyProcessorPipeline.from_pretrained(SAVED / "export", config_filename=name)
        assert pipeline.steps  # the registered step names it saved still resolve


def test_the_evaluation_loader_reads_the_saved_export():
    from lerobot_depth_wm.eval.data import load_policy, parse_source

    model = load_policy(parse_source(f"saved={SAVED / 'export'}"), device="cpu")
    assert model.policy.config.replinear_rank == 0
