"""precision=auto: bf16 only where the hardware computes it natively."""

import torch

import alda.perf.fastpath as fastpath
from alda.perf.fastpath import FastPath, cpu_bf16_flags, resolve_precision

SAPPHIRE_RAPIDS = "processor\t: 0\nflags\t\t: fpu avx2 avx512f avx512_bf16 amx_bf16 amx_tile\n"
EPYC_AVX2 = "processor\t: 0\nflags\t\t: fpu sse4_2 avx avx2 fma\n"
NEOVERSE = "processor\t: 0\nFeatures\t: fp asimd sve bf16 i8mm\n"


def test_native_bf16_is_read_from_the_cpus_flags():
    assert cpu_bf16_flags.__wrapped__(SAPPHIRE_RAPIDS) == ("avx512_bf16", "amx_bf16")
    assert cpu_bf16_flags.__wrapped__(EPYC_AVX2) == ()
    assert cpu_bf16_flags.__wrapped__(NEOVERSE) == ("bf16",)
    # avx512f alone (bf16 emulated through fp32) is not native bf16.
    assert cpu_bf16_flags.__wrapped__("flags : avx512f avx512bw\n") == ()


def test_auto_takes_bf16_only_where_native_and_an_explicit_setting_as_given(monkeypatch):
    monkeypatch.setattr(fastpath, "cpu_bf16_flags", lambda: ())
    assert resolve_precision("auto", "cpu")[0] == "fp32"
    assert resolve_precision("bf16", "cpu") == ("bf16", "speed.precision=bf16 as set")
    assert resolve_precision("auto", "cuda")[0] == "bf16"
    monkeypatch.setattr(fastpath, "cpu_bf16_flags", lambda: ("avx512_bf16",))
    precision, why = resolve_precision("auto", "cpu")
    assert precision == "bf16" and "avx512_bf16" in why


def test_auto_on_a_cpu_without_bf16_computes_exactly_what_fp32_does(monkeypatch):
    monkeypatch.setattr(fastpath, "cpu_bf16_flags", lambda: ())
    torch.manual_seed(0)
    net = torch.nn.Conv2d(3, 4, 3)
    frames = torch.randint(0, 256, (2, 3, 8, 8), dtype=torch.uint8)
    auto, fp32 = FastPath("auto").encode(net, frames), FastPath("fp32").encode(net, frames)
    assert torch.equal(auto, fp32)
    monkeypatch.setattr(fastpath, "cpu_bf16_flags", lambda: ("amx_bf16",))
    bf16 = FastPath("auto").encode(net, frames)
    assert torch.equal(bf16, FastPath("bf16").encode(net, frames))
    assert not torch.equal(bf16, fp32)
