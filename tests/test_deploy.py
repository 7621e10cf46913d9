"""The compiled low-latency frame step computes what the merged float32 PyTorch policy does, within its precision's
tolerance (bf16 <= 2e-2, fp32 <= 1e-4), compiled or not, and runs eagerly where no C++ compiler exists."""

import pytest
import torch

from lerobot_depth_wm import DepthLewmPolicy
from lerobot_depth_wm.deploy import compiled_step as deploy
from lerobot_depth_wm.cli import main as depth_wm


@pytest.fixture
def exported(tiny_rgbd, policy_kit, tmp_path):
    """(merged policy loaded from `depth-wm export`, real inputs of one frame step, their fp32 outputs)."""
    kit = policy_kit(tiny_rgbd)
    kit.save_trained_like(tmp_path / "ckpt")
    assert depth_wm(["export", str(tmp_path / "ckpt"), str(tmp_path / "out")]) == 0
    merged = DepthLewmPolicy.from_pretrained(tmp_path / "out").eval()
    inputs, reference = kit.frame_step_cases(merged)
    return merged, inputs, reference


def _max_diff(outputs, reference) -> float:
    assert all(o.dtype == torch.float32 and o.shape == r.shape for o, r in zip(outputs, reference, strict=True))
    return deploy.max_abs_diff(outputs, reference)


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_eager_step_matches_the_fp32_policy_within_its_tolerance(exported, precision):
    merged, inputs, reference = exported
    step = deploy.compiled_frame_step(merged, precision, compile=False)
    assert not step.compiled
    assert _max_diff(step(*inputs), reference) <= deploy.TOLERANCE[precision]


@pytest.mark.slow  # compiling with max_autotune takes ~40 s on 2 cores
@pytest.mark.skipif(deploy.cpp_compiler_problem() is not None, reason="inductor needs a C++ compiler")
def test_compiled_step_matches_the_fp32_policy(exported, monkeypatch):
    """The precision "auto" picks on this CPU: bf16 with AMX, fp32 without (where inductor's bf16 GEMM templates
    have also computed wrongly: the check in compiled_frame_step catches that, and this test would fail)."""
    merged, inputs, reference = exported
    from torch._inductor import freezing

    graph_inputs, freeze = [], freezing.freeze

    def counting_freeze(*args, **kwargs):  # the real freeze; records how many graph inputs it kept
        frozen, kept = freeze(*args, **kwargs)
        graph_inputs.append(len(kept))
        return frozen, kept

    monkeypatch.setattr(freezing, "freeze", counting_freeze)
    step = deploy.compiled_frame_step(merged, max_autotune=True)
    assert step.compiled and step.compile_s > 0
    tolerance = deploy.TOLERANCE[step.precision]
    for i in range(len(reference[0])):  # batch 1, the size it was compiled for, as a caller's fresh frames
        one = tuple(t[i].contiguous()[None] for t in inputs)
        assert _max_diff(step(*one), tuple(r[i : i + 1] for r in reference)) <= tolerance
    # Compiled once, up front (the real frames did not recompile it), and the weights became constants of the
    # graph (inductor's freezing, which its prepacked GEMM kernels need): it keeps the step's three inputs and none
    # of the weights. Passed in as inputs, the weights stay unfused ATen matmuls.
    n_weights = len(list(step.module.parameters()))
    assert n_weights > 50 and graph_inputs == [3], (graph_inputs, n_weights)


def test_without_a_cpp_compiler_the_step_warns_and_runs_eagerly(exported, monkeypatch):
    merged, inputs, reference = exported
    monkeypatch.setattr(deploy, "cpp_compiler_problem", lambda: "InvalidCxxCompiler: none found")
    with pytest.warns(UserWarning, match="no C\\+\\+ compiler"):
        step = deploy.compiled_frame_step(merged, "bf16")
    assert not step.compiled
    assert _max_diff(step(*inputs), reference) <= deploy.TOLERANCE["bf16"]


def test_auto_precision_is_bf16_with_native_bf16_and_fp32_without(exported, monkeypatch):
    merged, inputs, reference = exported
    for fast, precision, dtype in ((True, "bf16", torch.bfloat16), (False, "fp32", torch.float32)):
        monkeypatch.setattr(deploy, "has_fast_bf16", lambda device, fast=fast: fast)
        step = deploy.compiled_frame_step(merged, compile=False)  # precision="auto"
        assert step.precision == precision
        assert {p.dtype for p in step.module.parameters()} == {dtype}
        assert _max_diff(step(*inputs), reference) <= deploy.TOLERANCE[precision]
    with pytest.raises(deploy.ConfigError, match="'fp16'.*auto"):
        deploy.compiled_frame_step(merged, "fp16")


def _miscompiling(module, **kwargs):  # a compiler that builds a step 0.05 off, the size of the AVX2 fault
    def run(*args):
        z, pred = module(*args)
        return z, pred + 0.05
    return run


def _failing(module, **kwargs):  # a compiler that is there but fails on the first call
    def fail(*args):
        raise RuntimeError("linker said no")
    return fail


@pytest.mark.parametrize(
    "fake_compile, warning",
    [(_miscompiling, "differs from the float32 policy by 0.05"), (_failing, "compiling failed")],
    ids=["computes wrongly", "fails"],
)
def test_a_compile_that_fails_or_computes_wrongly_falls_back_to_eager(exported, monkeypatch, fake_compile, warning):
    """Neither a failing compiler nor one that miscompiles on the CPU at hand (as inductor's GEMM template on AVX2
    did with offset weights) reaches the caller: the compiled step is checked against the float32 policy on the
    example frame."""
    merged, inputs, reference = exported
    monkeypatch.setattr(deploy, "cpp_compiler_problem", lambda: None)
    monkeypatch.setattr(torch, "compile", fake_compile)
    with pytest.warns(UserWarning, match=warning):
        step = deploy.compiled_frame_step(merged, "fp32")
    assert not step.compiled
    assert _max_diff(step(*inputs), reference) <= deploy.TOLERANCE["fp32"]
