"""`depth-wm export --aoti`: the frame step compiled ahead of time loads without compiling, computes what the merged
float32 policy does, and is not run where it was not built for (another torch, a CPU lacking its instructions)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from lerobot_depth_wm import DepthLewmPolicy
from lerobot_depth_wm.deploy import aoti_export
from lerobot_depth_wm.deploy import compiled_step as deploy
from lerobot_depth_wm.cli import main as depth_wm


@pytest.mark.slow  # one AOTInductor compile of the tiny model, ~20 s on 2 cores (1 min with max_autotune)
@pytest.mark.skipif(deploy.cpp_compiler_problem() is not None, reason="inductor needs a C++ compiler")
def test_aoti_package_loads_without_compiling_matches_the_policy_and_is_refused_elsewhere(
    tiny_rgbd, policy_kit, tmp_path, monkeypatch, capsys
):
    kit = policy_kit(tiny_rgbd)
    kit.save_trained_like(tmp_path / "ckpt")
    out = tmp_path / "out"
    assert depth_wm(["export", str(tmp_path / "ckpt"), str(out), "--aoti", "--no-autotune"]) == 0
    printed = capsys.readouterr().out
    meta = json.loads((out / aoti_export.AOTI_META).read_text())
    ms = meta["step_ms_at_build"]  # both steps timed at build (no speed is asserted: that is the benchmarks' job)
    assert set(ms) == {"package", "eager"} and all(v > 0 for v in ms.values())
    assert f"s to compile; {ms['package']:.1f} ms per step against {ms['eager']:.1f} ms eager" in printed
    assert meta["torch"] == torch.__version__ and meta["precision"] == deploy.resolve_precision("auto")
    assert meta["max_autotune"] is False
    merged = DepthLewmPolicy.from_pretrained(out).eval()
    inputs, reference = kit.frame_step_cases(merged)

    from torch._inductor import cpp_builder

    def no_compiling(*args, **kwargs):
        raise AssertionError("load_frame_step compiled C++")

    # Loading runs the package's machine code: nothing of the model is compiled. (In a fresh process inductor
    # would first build its tiny vector-ISA probe; here the export already did, and the probe is cached.)
    with monkeypatch.context() as m:
        m.setattr(cpp_builder.CppBuilder, "build", no_compiling)
        step = aoti_export.load_frame_step(out)
    assert step.backend == "aoti" and step.compiled
    for i in range(3):  # one frame at a time, the shape it was compiled for
        one = tuple(t[i : i + 1].contiguous() for t in inputs)
        outputs = step(*one)
        assert all(o.dtype == torch.float32 for o in outputs)
        assert deploy.max_abs_diff(outputs, tuple(r[i : i + 1] for r in reference)) <= deploy.TOLERANCE[step.precision]
    with pytest.raises(aoti_export.BatchError, match="one frame"):
        step(*inputs)  # batch 3

    # A deployment machine without a C++ compiler (none on PATH): a fresh process loads it, quietly
    script = (f"from lerobot_depth_wm.deploy.aoti_export import load_frame_step\n"
              f"step = load_frame_step({str(out)!r})\nprint('backend', step.backend)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("CXX", "CC")} | {"PATH": str(Path(sys.executable).parent)}
    assert shutil.which("g++", path=env["PATH"]) is None
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "backend aoti" in proc.stdout
    assert "outdated" not in proc.stderr and "mismatch" not in proc.stderr, proc.stderr[-2000:]

    # A package from another torch, or from a CPU with instructions this one lacks, is never loaded
    for change, reason in (({"torch": "2.0.0"}, "built with torch 2.0.0"),
                           ({"cpu_flags": [*meta["cpu_flags"], "amx_imaginary"]}, "lacks \\(amx_imaginary\\)")):
        (out / aoti_export.AOTI_META).write_text(json.dumps(meta | change))
        with monkeypatch.context() as m:
            m.setattr(torch._inductor, "aoti_load_package", no_compiling)
            with pytest.warns(UserWarning, match=f"not using .*frame_step.pt2: .*{reason}.*Running eagerly; export again"):
                fallback = aoti_export.load_frame_step(out, policy=merged)
        assert fallback.backend == "eager"
        assert deploy.max_abs_diff(fallback(*inputs), reference) <= deploy.TOLERANCE[fallback.precision]


def test_a_package_that_computes_wrongly_is_not_written(tiny_rgbd, policy_kit, tmp_path, monkeypatch):
    """As inductor's bf16 GEMM templates did on an AVX2 CPU: export fails, naming the difference, and leaves
    no package."""
    kit = policy_kit(tiny_rgbd)
    kit.save_trained_like(tmp_path / "ckpt")
    merged = DepthLewmPolicy.from_pretrained(tmp_path / "ckpt").merged().eval()
    monkeypatch.setattr(deploy, "cpp_compiler_problem", lambda: None)
    monkeypatch.setattr(aoti_export, "cpp_compiler_problem", lambda: None)
    monkeypatch.setattr(torch._inductor, "aoti_compile_and_package",
                        lambda program, package_path, **_: open(package_path, "wb").close())

    def miscompiled(path):  # the exported program itself, 0.05 off
        def run(*args):
            z, pred = module(*args)
            return z, pred + 0.05
        return run

    module = deploy.deployable_module(merged, "fp32")
    monkeypatch.setattr(torch._inductor, "aoti_load_package", miscompiled)
    with pytest.raises(aoti_export.ConfigError, match="differs from the float32 policy by 0.05.*not written"):
        aoti_export.write_frame_step_package(merged, tmp_path, "fp32")
    assert not (tmp_path / aoti_export.AOTI_NAME).exists() and not (tmp_path / aoti_export.AOTI_META).exists()


def test_export_flags_and_a_folder_without_a_package_are_explained(tiny_rgbd, policy_kit, tmp_path, capsys):
    kit = policy_kit(tiny_rgbd)
    kit.save_trained_like(tmp_path / "ckpt")
    assert depth_wm(["export", str(tmp_path / "ckpt"), str(tmp_path / "out"), "--precision", "fp32"]) == 1
    assert "--precision applies to the --aoti / --aoti-monitor packages" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    assert depth_wm(["export", str(tmp_path / "ckpt"), str(tmp_path / "out")]) == 0
    with pytest.raises(aoti_export.CheckpointError, match="no frame_step.pt2.*--aoti --overwrite"):
        aoti_export.load_frame_step(tmp_path / "out")
    with pytest.raises(aoti_export.CheckpointError, match="no surprise_step.pt2.*--aoti-monitor --overwrite"):
        aoti_export.load_frame_step(tmp_path / "out", step=aoti_export.SurpriseStep)
