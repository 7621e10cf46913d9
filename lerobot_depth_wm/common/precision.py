"""Which devices compute fast in bfloat16: the one rule behind every `auto` precision of the project.

The policy's `dtype: auto` (what lerobot-train trains in), its `teacher_dtype: auto` (the stop-gradient teacher
pass), the compiled / AOTInductor deployment step's `--precision auto` and the benchmarks all ask
`has_fast_bf16(device)`:
- CUDA: yes.
- x86 CPUs with native bf16 matmul instructions: AMX tiles (`amx_bf16`, Intel Xeon 4th gen+) or AVX512-BF16
  (`avx512_bf16`, Intel Cooper Lake+, AMD Zen 4+). oneDNN runs PyTorch's bf16 matmuls on them at 4-4.5x
  float32's rate (2048^2 matmul on the project's 2-core machines, measured when this rule was planned: AMX
  1350 vs 300 GFLOP/s, AVX512-BF16 722 vs 175), and a training step at ~2-2.3x (the study recipe's
  lerobot-train step on the 2-core AVX512-BF16 EPYC: 2.26x, benchmarks/RESULTS.md).
- Any other CPU (AVX2-only x86, arm64 without a measured bf16 path): no. oneDNN emulates bf16 there by
  converting to float32 and back, several times slower than float32 itself.
The CPU's flags come from /proc/cpuinfo (what `lscpu` prints); where that file does not exist, from
PyTorch's own cpuinfo probes (`torch.cpu._is_amx_tile_supported`, `_is_avx512_bf16_supported`).
"""

from __future__ import annotations

import os
import platform
from collections.abc import Iterable
from functools import cache
from pathlib import Path

import torch

# Instruction-set flags (as /proc/cpuinfo and lscpu name them) with native bf16 matmuls, fastest first.
FAST_BF16_CPU_FLAGS = {"amx_bf16": "AMX", "avx512_bf16": "AVX512-BF16"}


@cache
def cpu_identity() -> tuple[str, frozenset[str]]:
    """(CPU model name, its instruction-set flags): Linux's /proc/cpuinfo; elsewhere platform's name, no flags."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return f"{platform.machine()} {platform.processor()}".strip(), frozenset()
    fields = dict(line.split(":", 1) for line in info.splitlines() if ":" in line)  # the last processor's
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    flags = fields.get("flags") or fields.get("Features") or ""  # x86 / arm64
    return fields.get("model name", platform.machine()), frozenset(flags.split())


def bf16_instructions(flags: Iterable[str]) -> str | None:
    """The native bf16 instructions among a CPU's `flags` ("AMX", "AVX512-BF16"), or None (float32 is faster)."""
    present = set(flags)
    return next((name for flag, name in FAST_BF16_CPU_FLAGS.items() if flag in present), None)


def cpu_bf16_instructions() -> str | None:
    """`bf16_instructions` of this machine's CPU."""
    flags = cpu_identity()[1]
    if flags:
        return bf16_instructions(flags)
    if torch.cpu._is_amx_tile_supported():  # no /proc/cpuinfo: ask PyTorch's cpuinfo
        return "AMX"
    return "AVX512-BF16" if torch.cpu._is_avx512_bf16_supported() else None


def has_fast_bf16(device: torch.device | str) -> bool:
    """Whether bfloat16 matmuls on `device` are faster than float32 ones (CUDA; CPUs with AMX or AVX512-BF16)."""
    device = torch.device(device)
    if device.type == "cuda":
        return True
    return device.type == "cpu" and cpu_bf16_instructions() is not None


def auto_dtype(device: torch.device | str) -> str:
    """What `auto` means on `device`: "bfloat16" where `has_fast_bf16`, else "float32"."""
    return "bfloat16" if has_fast_bf16(device) else "float32"


def compute_dtype(device: torch.device | str, param_dtype: torch.dtype) -> str:
    """The dtype matmuls run in right now on `device`: autocast's when it is on, else the parameters'."""
    device_type = torch.device(device).type
    if torch.is_autocast_enabled(device_type):
        return str(torch.get_autocast_dtype(device_type)).removeprefix("torch.")
    return str(param_dtype).removeprefix("torch.")


def cpu_description() -> str:
    """The CPU as results name it: model name, native bf16 instructions if any, core count."""
    bf16 = cpu_bf16_instructions()
    return f"{cpu_identity()[0]} ({bf16 or 'no native bf16'}), {os.cpu_count()} cores"
