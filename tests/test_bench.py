"""`alda bench`'s update timing: interleaved variants, FLOPs counted over real updates."""

import torch

from alda.bench import _filled_replay, time_updates


def test_time_updates_counts_more_flops_for_the_straightforward_computation():
    buf = _filled_replay(action_dim=2, n=300)
    out = time_updates({"fast": {}, "straightforward": {"reuse_encoder_pass": False}},
                       batch_size=2, action_dim=2, repeats=1, device=torch.device("cpu"),
                       buf=buf)
    assert set(out) == {"fast", "straightforward"}
    (fast_ms, fast_gflop), (slow_ms, slow_gflop) = out["fast"], out["straightforward"]
    assert fast_ms > 0 and slow_ms > 0
    # Per sample the fast path encodes 4 online + 3 target frames; the straightforward one
    # encodes obs and next obs stacks (6 online, +3 for the actor on every other update)
    # plus the same 3 target frames: strictly more work, never the same count.
    assert slow_gflop > 1.1 * fast_gflop
