"""One rule for "this device has fast bf16" (common/precision.py), used by every `auto` precision."""

import pytest
import torch

from lerobot_depth_wm import DepthLewmConfig
from lerobot_depth_wm.common import precision
from lerobot_depth_wm.deploy.compiled_step import resolve_precision
from lerobot_depth_wm.model.teacher import teacher_pass_dtype

# The instruction-set flags that matter, as /proc/cpuinfo lists them on the project's three CPU kinds
# (abridged: every kind also has sse..avx2, fma, f16c).
X86_COMMON = {"sse4_2", "avx", "avx2", "fma", "f16c", "bmi2"}
CPU_KINDS = {
    "Intel Xeon (AMX)": (X86_COMMON | {"avx512f", "avx512bw", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_tile", "amx_int8"}, "AMX"),
    "AMD EPYC (AVX512-BF16)": (X86_COMMON | {"avx512f", "avx512bw", "avx512_bf16", "avx512_vnni"}, "AVX512-BF16"),
    "AMD EPYC (AVX2 only)": (X86_COMMON, None),
    "AVX-512 without bf16": (X86_COMMON | {"avx512f", "avx512bw", "avx512_vnni"}, None),
}


@pytest.fixture
def cpu_kind(monkeypatch):
    """Make this machine's CPU look like one of CPU_KINDS (its /proc/cpuinfo model name and flags)."""
    def pretend(kind: str) -> str | None:
        flags, expected = CPU_KINDS[kind]
        monkeypatch.setattr(precision, "cpu_identity", lambda: (kind, frozenset(flags)))
        return expected
    return pretend


@pytest.mark.parametrize("kind", list(CPU_KINDS))
def test_every_auto_precision_follows_the_cpus_bf16_instructions(kind, cpu_kind):
    native = cpu_kind(kind)
    assert precision.bf16_instructions(CPU_KINDS[kind][0]) == native
    assert precision.cpu_bf16_instructions() == native
    fast = native is not None
    assert precision.has_fast_bf16("cpu") is fast
    assert DepthLewmConfig(device="cpu").dtype == ("bfloat16" if fast else "float32")  # the policy's dtype: auto
    assert teacher_pass_dtype("auto", torch.device("cpu")) is (torch.bfloat16 if fast else None)
    assert resolve_precision("auto") == ("bf16" if fast else "fp32")  # the compiled / AOTInductor step
    assert (native or "no native bf16") in precision.cpu_description()


def test_explicit_precisions_are_kept_on_every_cpu(cpu_kind):
    for kind in CPU_KINDS:
        cpu_kind(kind)
        assert DepthLewmConfig(device="cpu", dtype="float32").dtype == "float32"
        assert DepthLewmConfig(device="cpu", dtype="bfloat16").dtype == "bfloat16"
        assert teacher_pass_dtype("float32", torch.device("cpu")) is None
        assert resolve_precision("fp32") == "fp32"


def test_cuda_counts_as_fast_and_other_devices_do_not():
    assert precision.has_fast_bf16("cuda") and precision.auto_dtype("cuda") == "bfloat16"
    assert not precision.has_fast_bf16("mps") and precision.auto_dtype("meta") == "float32"


def test_without_cpuinfo_flags_pytorchs_own_probes_decide(monkeypatch):
    monkeypatch.setattr(precision, "cpu_identity", lambda: ("arm64", frozenset()))  # e.g. macOS: no /proc/cpuinfo
    expected = "AMX" if torch.cpu._is_amx_tile_supported() else (
        "AVX512-BF16" if torch.cpu._is_avx512_bf16_supported() else None)
    assert precision.cpu_bf16_instructions() == expected


def test_this_machines_flags_agree_with_pytorchs_probes():
    flags = precision.cpu_identity()[1]
    if not flags:
        pytest.skip("no /proc/cpuinfo flags on this machine")
    assert ("avx512_bf16" in flags) == torch.cpu._is_avx512_bf16_supported()  # both read CPUID


def test_compute_dtype_names_autocast_or_the_parameters():
    assert precision.compute_dtype("cpu", torch.float32) == "float32"
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert precision.compute_dtype("cpu", torch.float32) == "bfloat16"
