"""alda.perf.runtime.tune_allocator: freed activations stay in the process instead of being
page-faulted in again on every update. Counted in page faults, not timed."""

import os
import subprocess
import sys

import pytest

from alda.perf import runtime

pytestmark = pytest.mark.skipif(not runtime.is_glibc(), reason="glibc malloc only")

# Allocate, touch and free a 64 MiB tensor (above glibc's largest default mmap threshold,
# 32 MiB, like an update's biggest activations) again and again; print the page faults
# of the last ten cycles. The warm-up cycles let the tuned heap reach its working size:
# PyTorch allocates 64-byte aligned, and an aligned request of the size just freed does
# not always fit the freed block, so the heap first grows by a few blocks.
SCRIPT = """
import resource, sys, torch
from alda.perf.runtime import tune_allocator
tuned = tune_allocator() if sys.argv[1] == "tune" else False
def cycle():
    x = torch.empty(16 << 20)
    x.fill_(1.0)
    del x
for _ in range(30):
    cycle()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    cycle()
print(tuned, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""
PAGES = (64 << 20) // 4096


def _faults(mode: str, **env: str) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", SCRIPT, mode], capture_output=True,
                         text=True, check=True, env={**os.environ, **env}).stdout.split()
    return out[0], int(out[1])


def test_tuned_allocator_reuses_freed_memory_without_page_faults():
    tuned, faults = _faults("tune")
    assert tuned == "True"
    assert faults < PAGES // 4  # freed blocks are reused: (almost) no new pages


def test_default_allocator_faults_every_page_in_again():
    # What the tuning removes: each cycle maps a fresh block and faults all its pages.
    tuned, faults = _faults("default")
    assert tuned == "False"
    assert faults > 9 * PAGES


def test_alda_malloc_default_keeps_the_platform_settings():
    tuned, faults = _faults("tune", ALDA_MALLOC="default")
    assert tuned == "False"
    assert faults > 9 * PAGES


def test_every_alda_command_tunes_the_allocator(monkeypatch, tmp_path):
    from alda import cli

    monkeypatch.setitem(runtime._state, "tuned", False)
    calls = []
    monkeypatch.setattr(runtime, "tune_allocator", lambda: calls.append(1) or True)
    with pytest.raises(SystemExit):  # an argparse error still comes after parsing only
        cli.main(["eval"])
    assert calls == []
    cli.main(["compare", str(tmp_path / "missing-a"), str(tmp_path / "missing-b")])
    assert calls == [1]


# Three updates of a small agent from one seed; prints a digest of every parameter.
UPDATES = """
import hashlib, sys, numpy as np, torch
from alda.perf.runtime import tune_allocator
if sys.argv[1] == "tune":
    assert tune_allocator()
torch.use_deterministic_algorithms(True)
torch.backends.mkldnn.deterministic = True
from alda.agents import make
from alda.replay import ReplayBuffer
rng = np.random.default_rng(0)
buf = ReplayBuffer(100, (3, 64, 64), 2, 3, seed=0)
buf.add_first(rng.integers(0, 256, (9, 64, 64), dtype=np.uint8))
for i in range(40):
    frame = rng.integers(0, 256, (9, 64, 64), dtype=np.uint8)
    buf.add(rng.uniform(-1, 1, 2), float(i % 3), frame, False)
torch.manual_seed(0)
agent = make("alda", (9, 64, 64), 2, batch_size=16)
for s in range(3):
    agent.update(buf, s)
h = hashlib.sha256()
for p in agent.state_dict().values():
    h.update(p.detach().contiguous().numpy().tobytes())
print(h.hexdigest())
"""


def _digest(mode: str) -> str:
    return subprocess.run([sys.executable, "-c", UPDATES, mode], capture_output=True,
                          text=True, check=True).stdout.strip()


@pytest.mark.slow
def test_tuned_allocator_trains_bit_identically():
    # The tuning changes where freed memory goes, never a computed value.
    tuned, default = _digest("tune"), _digest("default")
    assert len(tuned) == 64
    if tuned != default and _digest("default") != default:
        # Then no allocator comparison can be made on this CPU: its kernels differ from
        # run to run even in deterministic mode (seen once on a CI machine without the
        # deterministic flags).
        pytest.skip("the CPU kernels are not run-to-run deterministic on this machine")
    assert tuned == default


def test_unknown_alda_malloc_value_is_one_clear_error(monkeypatch, capsys):
    from alda import cli

    monkeypatch.setitem(runtime._state, "tuned", False)
    monkeypatch.setenv("ALDA_MALLOC", "off")
    assert cli.main(["compare", "a", "b"]) == 2
    err = capsys.readouterr().err
    assert "ALDA_MALLOC='off'" in err and "accepted: tuned, default" in err
