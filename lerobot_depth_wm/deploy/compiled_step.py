"""The RGB-only frame step at low latency on CPU: compiled by torch.compile with frozen weights, bf16 where the CPU has it.

    step = compiled_frame_step(policy)                 # merged policy (DepthLewmPolicy.from_pretrained(export))
    latent, prediction = step(image, past_latents, action_blocks)   # float32 in, float32 out

The same computation as `steps.FrameStep` (encode the newest frame, predict the next latent), run by
PyTorch's inductor: the weights are frozen into the graph as constants (`freezing`), so oneDNN / inductor's
C++ GEMM templates use AMX bf16 micro-kernels with the bias, GELU and residual adds fused into them
(`max_autotune`), the elementwise ops between them become a few C++ loops, and a C++ wrapper calls the
kernels one after the other without going back to Python (`cpp_wrapper`, 3-14 % at batch 1). On a 2-core Xeon
with AMX it runs one 224-px frame in 9.6-10.4 ms back to back (best call of a run; medians 10.3-12.3 ms) and in
13 ms when the machine idled 50 ms before the frame, against 19-24 ms for eager bf16, 25-30 ms for float32 eager
PyTorch and 22-24 ms for ONNX Runtime (benchmarks/RESULTS.md, the table at the top). Compiling takes 0.5-2
minutes on such a machine, once per process (inductor's cache makes later starts faster); max_autotune times
its kernel choices while compiling, so compile on a quiet machine.

Precision: "bf16" holds the whole model in bfloat16 and differs from the float32 PyTorch policy by up to ~1e-2
in the latents (tested <= 2e-2); "fp32" keeps float32 (tested <= 1e-4). "auto" (the default) picks bf16 on CPUs
with native bf16 (AMX or AVX512-BF16, common/precision.py's one rule) and fp32 elsewhere: without them bf16 is
the slow one (2-core AMD EPYC, AVX2 only, 224 px, in bench_targets.py: compiled fp32 38.8 ms, eager fp32
52.5 ms, eager bf16 251 ms; compiled bf16 78.6 ms in a one-off script). The compiled bf16 step was timed on AMX
only; on an AVX512-BF16 CPU, `bench_targets.py` times both precisions.
Without a working C++ compiler (inductor's CPU backend needs one), if compiling fails, or if the compiled step
is not within its tolerance of the float32 policy on the example frame (a compiler fault on this CPU), the step
warns and runs the same module eagerly, which computes the same numbers at eager speed.
"""

from __future__ import annotations

import contextlib
import copy
import time
import warnings
from collections.abc import Callable

import torch
from torch import Tensor, nn

from lerobot_depth_wm.common.errors import ConfigError
from lerobot_depth_wm.common.precision import has_fast_bf16
from lerobot_depth_wm.deploy.steps import FrameStep

PRECISIONS = {"bf16": torch.bfloat16, "fp32": torch.float32}  # and "auto": bf16 with native bf16, fp32 without
TOLERANCE = {"bf16": 2e-2, "fp32": 1e-4}  # max abs difference to the float32 PyTorch policy (tests)


def max_abs_diff(outputs: tuple[Tensor, ...], reference: tuple[Tensor, ...]) -> float:
    """The largest absolute difference between two frame steps' outputs (latent, prediction), in float32."""
    return max(float((o.float() - r.float()).abs().max()) for o, r in zip(outputs, reference, strict=True))


class CastFrameStep(nn.Module):
    """A step over a copy of the model in `dtype`: float32 inputs and outputs, `dtype` inside.

    `step` is `FrameStep` (deployment) or another module of its signature, (image, latents, action blocks) ->
    (latent, prediction), with an `example_inputs(config, batch_size)` (the monitor's `SurpriseStep`).
    """

    def __init__(self, model: nn.Module, dtype: torch.dtype, step: type[nn.Module] = FrameStep):
        super().__init__()
        self.dtype = dtype
        self.step = step(copy.deepcopy(model).to(dtype)).eval()

    def forward(self, image: Tensor, latents: Tensor, action_blocks: Tensor) -> tuple[Tensor, Tensor]:
        z, pred = self.step(image.to(self.dtype), latents.to(self.dtype), action_blocks.to(self.dtype))
        return z.float(), pred.float()


class DeployedStep:
    """A callable frame step (inference mode) that records how it was built.

    Attributes: precision ("bf16" / "fp32"); backend ("inductor": compiled in this process, "aoti": an
    AOTInductor package loaded from an export, "eager": not compiled, or fell back); compiled (backend is not
    "eager"); compile_s (seconds compiling took in this process, including the first call; 0 for a package);
    module (the eager CastFrameStep).
    """

    def __init__(self, module: CastFrameStep, fn: Callable, precision: str, backend: str = "eager",
                 compile_s: float = 0.0):
        self.module, self._fn, self.precision, self.backend, self.compile_s = module, fn, precision, backend, compile_s

    @property
    def compiled(self) -> bool:
        return self.backend != "eager"

    def __call__(self, image: Tensor, latents: Tensor, action_blocks: Tensor) -> tuple[Tensor, Tensor]:
        # Contiguous, as the graph was compiled: a permuted (H, W, 3) camera frame would fail its stride guard
        # and compile it again. TorchDynamo re-traces under freezing if a new batch size recompiles it.
        inputs = (image.contiguous(), latents.contiguous(), action_blocks.contiguous())
        with torch.inference_mode(), (frozen_weights() if self.backend == "inductor" else contextlib.nullcontext()):
            return self._fn(*inputs)


def frozen_weights():
    """Inductor's `freezing` where TorchDynamo reads it: in the global config while it traces.

    Given only in `torch.compile(options=...)`, the flag reaches inductor but not TorchDynamo, which then passes
    the weights in as graph inputs; nothing is frozen and the linears stay unfused ATen calls (1.9x slower
    here). Every call of the compiled step runs under it, so a recompile (another batch size) freezes too.
    """
    from torch._inductor import config as inductor_config

    return inductor_config.patch(freezing=True)


def cpp_compiler_problem() -> str | None:
    """Why inductor's CPU backend cannot compile here (no working C++ compiler), or None."""
    try:
        from torch._inductor import cpp_builder

        cpp_builder.get_cpp_compiler()
    except Exception as err:  # InvalidCxxCompiler, or an import problem on an unusual build
        return f"{type(err).__name__}: {err}"
    return None


def resolve_precision(precision: str) -> str:
    """"auto" -> "bf16" on a CPU with native bf16 (AMX, AVX512-BF16; common/precision.py), "fp32" on one
    without; "bf16" / "fp32" as given."""
    if precision == "auto":
        return "bf16" if has_fast_bf16("cpu") else "fp32"
    if precision not in PRECISIONS:
        raise ConfigError(f"precision={precision!r}: pick one of {['auto', *sorted(PRECISIONS)]}.")
    return precision


def deployable_module(policy, precision: str, step: type[nn.Module] = FrameStep) -> CastFrameStep:
    """The `step` (default the frame step) of a merged, eval-mode, CPU, RGB-only ViT policy in `precision`
    ("bf16" / "fp32"), without gradients; ConfigError for a policy that has no such step."""
    if policy.config.encoder_type != "vit" or policy.model.state_encoder is not None:
        raise ConfigError(
            "The compiled frame step is the RGB-only ViT world model's; this policy has "
            f"encoder_type={policy.config.encoder_type!r}, use_state={policy.config.use_state}."
        )
    if any(p.device.type != "cpu" for p in policy.parameters()):
        raise ConfigError("The compiled frame step is for CPU deployment: move the policy to the CPU first.")
    module = CastFrameStep(policy.model, PRECISIONS[precision], step).eval()
    module.requires_grad_(False)
    return module


def compiled_frame_step(policy, precision: str = "auto", compile: bool = True, max_autotune: bool = True,
                        step: type[nn.Module] = FrameStep) -> DeployedStep:
    """The RGB-only frame step of a merged, eval-mode, CPU policy, compiled for batch-1 latency.

    `step` selects the graph: `FrameStep` (encode the newest frame, predict the next latent) or another step
    of its signature, such as the surprise monitor's `SurpriseStep`.

    `compile=False` gives the eager module (the same numbers). `max_autotune` lets inductor benchmark its C++
    GEMM templates against oneDNN per matmul shape (the faster choice; without it, compiling is quicker and
    the step ~25 % slower). Compiles at once on example inputs of batch 1, so a failure shows here (and falls
    back to eager with a warning) rather than at the first frame; other batch sizes recompile on first use.
    The compiled step's output on those inputs is checked against the float32 policy's: within the precision's
    tolerance (TOLERANCE), or twice the eager step's own difference where bf16 rounding alone exceeds it. A
    compiler that gets it wrong also falls back to eager, with a warning.
    """
    precision = resolve_precision(precision)
    module = deployable_module(policy, precision, step)
    eager = DeployedStep(module, module, precision)
    if not compile:
        return eager
    problem = cpp_compiler_problem()
    if problem is not None:
        warnings.warn(f"compiled_frame_step: no C++ compiler for inductor ({problem}); running eagerly.", stacklevel=2)
        return eager
    # `freezing` is not among the options: TorchDynamo would not see it there (`frozen_weights` sets it)
    options = {"max_autotune": max_autotune, "cpp_wrapper": True,  # no Python between kernels
               "autotune_num_choices_displayed": 0, "max_autotune_report_choices_stats": False}  # no tables on stderr
    compiled = torch.compile(module, options=options)
    # Example inputs made outside inference mode, like a caller's frames: inference tensors would fail
    # TorchDynamo's guards on the first real frame, which would then compile the step a second time.
    example = step.example_inputs(policy.config, 1)
    start = time.perf_counter()
    try:
        with torch.inference_mode(), frozen_weights(), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="TypedStorage is deprecated")  # inductor-internal
            outputs = compiled(*example)
    except Exception as err:  # a compiler that is there but fails (headers, linker, an inductor bug)
        warnings.warn(f"compiled_frame_step: compiling failed ({type(err).__name__}: {err}); running eagerly.",
                      stacklevel=2)
        return eager
    compile_s = time.perf_counter() - start
    problem = check_against_fp32(policy, module, precision, outputs, example)
    if problem is not None:
        warnings.warn(f"compiled_frame_step: {problem}; running eagerly. max_autotune=False uses fewer of "
                      "inductor's kernels and may compile correctly.", stacklevel=2)
        return eager
    return DeployedStep(module, compiled, precision, "inductor", compile_s)


def check_against_fp32(policy, module: CastFrameStep, precision: str, outputs: tuple[Tensor, Tensor],
                       example: tuple[Tensor, ...]) -> str | None:
    """None if a compiled step's `outputs` on `example` are within `precision`'s tolerance of the float32
    policy's, else what is wrong (a compiler fault on this CPU).

    Allowed: TOLERANCE[precision], or twice the eager `module`'s own difference where bf16 rounding alone
    exceeds it on a given model.
    """
    with torch.inference_mode():  # the eager step, and the float32 policy (what TOLERANCE is measured to)
        eager_out = module(*example)
        expected = eager_out if precision == "fp32" else CastFrameStep(policy.model, torch.float32, type(module.step))(*example)
    diff, eager_diff = max_abs_diff(outputs, expected), max_abs_diff(eager_out, expected)
    allowed = max(TOLERANCE[precision], 2 * eager_diff)
    if diff <= allowed:  # False for NaN
        return None
    return (f"the compiled {precision} step differs from the float32 policy by {diff:.3g} on an example frame, the "
            f"eager {precision} step by {eager_diff:.3g} (allowed {allowed:.3g}): a compiler fault on this CPU "
            f"({torch.backends.cpu.get_cpu_capability()}, torch {torch.__version__})")
