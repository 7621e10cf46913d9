"""The RGB-only frame step as an AOTInductor package: compiled once by `depth-wm export --aoti`, then loaded by
every later process in seconds where `deploy.compiled_frame_step` compiles for 0.5-2 minutes, and runs as fast
(224 px, 2-core AVX2 CPU: 3.4-4.4 s in a fresh process, policy and check included, against an 81 s compile;
benchmarks/RESULTS.md).

    depth-wm export CHECKPOINT OUT --aoti            # OUT/frame_step.pt2 and OUT/frame_step.json, next to the policy
    step = load_frame_step(OUT)                      # no compiling; checked against OUT's float32 policy
    latent, prediction = step(image, past_latents, action_blocks)   # batch 1, float32 in and out

The package holds the graph `deploy.compiled_frame_step` compiles in-process (frozen weights, max_autotune GEMM
templates, C++ wrapper), compiled ahead of time. It is machine code for the CPU it was built on (inductor
compiles with -march=native) and for one torch build: `frame_step.json` records both. `load_frame_step` does not
load a package built with another torch or on a CPU with instruction-set flags this one lacks (it would crash
or compute garbage). It warns, says to export again on this machine, and runs the step eagerly. So build the
package on the deployment machine or on one with the same CPU model, e.g. as the robot's install step.
Packages are not pushed to the Hub (`depth-wm push` uploads the policy only).

`depth-wm export CHECKPOINT OUT --aoti-monitor` packages the surprise monitor's step the same way
(`surprise_step.pt2`, the graph of `deploy.steps.SurpriseStep`); `SurpriseMonitor(OUT, compile=True)` and
`depth-wm monitor OUT ... --compile` then load it instead of compiling.

Start-up: most of the first package load in a process (~3 s of 3.4-4.4 s on a 2-core CPU) is inductor probing
the CPU's vector ISA by building a test program with the C++ compiler, only to compare it with the package's
metadata. With `TORCHINDUCTOR_VEC_ISA_OK=1` in the environment inductor trusts the CPU's flags instead (the
check here has compared them already): 1.6 s. It applies to the whole process, so leave it unset in a process
that also compiles with an older compiler.
"""

from __future__ import annotations

import contextlib
import json
import time
import warnings
from inspect import signature
from pathlib import Path

import torch
from torch import Tensor

from lerobot_depth_wm.deploy.compiled_step import (
    DeployedStep,
    check_against_fp32,
    cpp_compiler_problem,
    deployable_module,
    resolve_precision,
)
from lerobot_depth_wm.common.errors import BatchError, CheckpointError, ConfigError
from lerobot_depth_wm.common.precision import cpu_identity  # the CPU's flags, also what picks bf16
from lerobot_depth_wm.deploy.steps import SurpriseStep
from lerobot_depth_wm.deploy.steps import FrameStep

PACKAGES = {FrameStep: ("frame_step", "--aoti"), SurpriseStep: ("surprise_step", "--aoti-monitor")}  # file stem, export flag


def package_files(step: type = FrameStep) -> tuple[str, str]:
    """The package's file names for `step`: (the .pt2 package, its .json metadata)."""
    stem = PACKAGES[step][0]
    return f"{stem}.pt2", f"{stem}.json"


AOTI_NAME, AOTI_META = package_files(FrameStep)


def has_package(folder: Path, step: type = FrameStep) -> bool:
    """Whether `folder` holds the package of `step` and its metadata."""
    return all((folder / name).is_file() for name in package_files(step))


def incompatibility(meta: dict) -> str | None:
    """Why the package described by `meta` must not run here, or None."""
    model, flags = cpu_identity()
    if meta["torch"] != torch.__version__:
        return f"it was built with torch {meta['torch']}, this is torch {torch.__version__}"
    missing = sorted(set(meta["cpu_flags"]) - flags)
    if missing:
        shown = ", ".join(missing[:8]) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
        return (f"it was compiled (-march=native) on a {meta['cpu']}, whose instruction-set flags this {model} "
                f"lacks ({shown})")
    if not meta["cpu_flags"] and meta["cpu"] != model:  # no flags to compare: only the same CPU model is safe
        return f"it was built on a {meta['cpu']}, this is a {model}"
    return None


def write_frame_step_package(policy, folder: Path, precision: str = "auto", max_autotune: bool = True,
                             step: type = FrameStep) -> dict:
    """Compile `step` (the frame step, or the monitor's SurpriseStep) of a merged, eval-mode CPU policy into
    folder/frame_step.pt2 (surprise_step.pt2) for this CPU.

    The package is checked against the float32 policy on an example frame (the rule of deploy.TOLERANCE) and
    not written if it is off. Returns the metadata written to folder/frame_step.json (surprise_step.json).
    """
    precision = resolve_precision(precision)
    module = deployable_module(policy, precision, step)
    problem = cpp_compiler_problem()
    if problem is not None:
        raise ConfigError(f"--aoti needs a C++ compiler for inductor ({problem}): install g++ (or clang) and export "
                          "again, or deploy with ONNX Runtime (--onnx).")
    example = step.example_inputs(policy.config, 1)
    package, meta_name = (folder / name for name in package_files(step))
    start = time.perf_counter()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="TypedStorage is deprecated")  # inductor-internal
        program = torch.export.export(module, example)
        options = {"freezing": True,  # weights become constants, prepacked for the GEMM templates
                   "max_autotune": max_autotune, "autotune_num_choices_displayed": 0,
                   "max_autotune_report_choices_stats": False}  # no tables on stderr
        torch._inductor.aoti_compile_and_package(program, package_path=str(package), inductor_configs=options)
    compile_s = time.perf_counter() - start
    runner = _load_package(package)
    with torch.inference_mode():
        outputs = runner(*example)
    problem = check_against_fp32(policy, module, precision, outputs, example)
    if problem is not None:
        package.unlink()
        hint = " Export with --precision fp32." if precision == "bf16" else ""
        raise ConfigError(f"--aoti: {problem}; the package is not written.{hint} Without --aoti, "
                          "deploy.compiled_frame_step falls back to eager PyTorch on such a CPU.")
    model, flags = cpu_identity()
    input_names = list(signature(step.forward).parameters)  # image, past_latents | history, action_blocks
    meta = {
        "precision": precision,
        "torch": torch.__version__,
        "cpu": model,
        "cpu_flags": sorted(flags),
        "max_autotune": max_autotune,
        "compile_s": round(compile_s, 1),
        "step_ms_at_build": step_ms({"package": runner, "eager": module}, example),
        "inputs": {name: list(x.shape) for name, x in zip(input_names[1:], example, strict=True)},  # batch 1
    }
    meta_name.write_text(json.dumps(meta, indent=2) + "\n")
    return meta


def step_ms(steps: dict, example: tuple[Tensor, ...], rounds: int = 3, calls: int = 5) -> dict[str, float]:
    """Milliseconds per call of each step on `example`: best of `rounds` interleaved rounds of `calls` calls.

    Recorded at build time because autotuning chooses kernels by timing them, so two builds on a busy machine
    can differ in speed (benchmarks/RESULTS.md, "The online surprise monitor"); a package no faster than the
    eager step is worth building again on a quiet machine. One measurement, on the machine as it was then."""
    best = dict.fromkeys(steps, float("inf"))
    with torch.inference_mode():
        for fn in steps.values():
            fn(*example)  # warm-up
        for _ in range(rounds):
            for name, fn in steps.items():
                start = time.perf_counter()
                for _ in range(calls):
                    fn(*example)
                best[name] = min(best[name], (time.perf_counter() - start) / calls * 1e3)
    return {name: round(ms, 2) for name, ms in best.items()}


def _load_package(path: Path):
    """torch's AOTI loader. Where no C++ compiler exists (a robot may have none; loading needs none), inductor's
    vector-ISA probe, which the loader runs only to compare with the package's metadata, fails, and torch then
    warns that the package is "outdated" and loads it by its legacy route. `incompatibility` has compared the CPU
    flags already, so there the probe is told to trust them: `cpp.vec_isa_ok` for the base probe of each ISA,
    and `_trusting_sub_probes` for the extra builds AVX-512 (bf16, VNNI) and AMX try on top of it (nothing can
    compile in such a process anyway)."""
    from torch._inductor import config as inductor_config

    if cpp_compiler_problem() is None:
        return torch._inductor.aoti_load_package(str(path))
    with inductor_config.patch({"cpp.vec_isa_ok": True}), _trusting_sub_probes():
        return torch._inductor.aoti_load_package(str(path))


@contextlib.contextmanager
def _trusting_sub_probes():
    """Inductor's VecISA.check_build (compile a snippet using the ISA) answers yes while inside: the CPU's flags,
    already checked against the package's, stand in for a compiler this process does not have."""
    from torch._inductor import cpu_vec_isa

    original = cpu_vec_isa.VecISA.check_build
    cpu_vec_isa.VecISA.check_build = lambda self, code: True
    try:
        yield
    finally:
        cpu_vec_isa.VecISA.check_build = original


class _BatchOne:
    """The loaded package, which takes exactly the shapes it was compiled for: a clear error for any other."""

    def __init__(self, runner, shapes: dict[str, list[int]], name: str):
        self.runner, self.shapes, self.name = runner, shapes, name

    def __call__(self, *inputs: Tensor) -> tuple[Tensor, Tensor]:
        for (name, shape), x in zip(self.shapes.items(), inputs, strict=True):
            if list(x.shape) != shape:
                raise BatchError(f"{self.name} takes {name} of shape {tuple(shape)} (one frame), got {tuple(x.shape)}; "
                                 "call it once per frame, or use deploy.compiled_frame_step for batches.")
        return self.runner(*(x.float().contiguous() for x in inputs))


def load_frame_step(folder: str | Path, policy=None, step: type = FrameStep) -> DeployedStep:
    """The frame step (or the monitor's `step=SurpriseStep`) from a `depth-wm export --aoti` (`--aoti-monitor`)
    folder, without compiling (backend "aoti").

    `policy` is the folder's merged policy if already loaded (else it is loaded from `folder`); it is the eager
    fallback and the reference of the check: the package's output on an example frame must be within its
    precision's tolerance of the float32 policy. A package built with another torch or for another CPU, or one
    that fails the check, is not used: a warning says why and the step runs eagerly.
    """
    folder = Path(folder)
    name, meta_name = package_files(step)
    flag = PACKAGES[step][1]
    if not has_package(folder, step):
        raise CheckpointError(f"{folder} has no {name} (with {meta_name}): write it with "
                              f"`depth-wm export CHECKPOINT {folder} {flag} --overwrite` on this machine.")
    if policy is None:
        from lerobot_depth_wm.modeling_depth_lewm import DepthLewmPolicy

        policy = DepthLewmPolicy.from_pretrained(folder).eval()
    loaded, problem = try_package(folder, policy, step)
    if loaded is not None:
        return loaded
    warnings.warn(f"load_frame_step: not using {folder / name}: {problem}. Running eagerly; export again on this "
                  f"machine (`depth-wm export CHECKPOINT {folder} {flag} --overwrite`).", stacklevel=2)
    precision = json.loads((folder / meta_name).read_text())["precision"]
    module = deployable_module(policy, precision, step)
    return DeployedStep(module, module, precision)


def try_package(folder: Path, policy, step: type = FrameStep, precision: str | None = None,
                ) -> tuple[DeployedStep | None, str | None]:
    """(the folder's package of `step` as a DeployedStep, None), or (None, why it cannot be used here); the
    folder holds that package (`has_package`).

    Not usable: one built with another torch or for a CPU with flags this one lacks, one of another
    precision than `precision` asks for (None: any), or one whose output on an example frame is off the float32
    policy's by more than its precision's tolerance. The caller picks the fallback (load_frame_step runs
    eagerly, the monitor compiles)."""
    name, meta_name = package_files(step)
    meta = json.loads((folder / meta_name).read_text())
    wanted = meta["precision"] if precision is None else resolve_precision(precision)
    problem = incompatibility(meta) or (
        None if meta["precision"] == wanted else f"it is {meta['precision']}, precision={precision!r} asks for {wanted}")
    if problem is not None:
        return None, problem
    module = deployable_module(policy, wanted, step)
    example = step.example_inputs(policy.config, 1)
    runner = _BatchOne(_load_package(folder / name), meta["inputs"], name)
    with torch.inference_mode():
        problem = check_against_fp32(policy, module, wanted, runner(*example), example)
    if problem is not None:
        return None, problem
    return DeployedStep(module, runner, wanted, "aoti"), None
