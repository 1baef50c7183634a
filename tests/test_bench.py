"""`alda bench`'s update timing: interleaved variants, FLOPs counted over real updates."""

import pytest
import torch

from alda.perf.bench import _filled_replay, time_updates


def test_time_updates_counts_more_flops_for_the_straightforward_computation():
    buf = _filled_replay(action_dim=2, n=300)
    out = time_updates({"fast": {}, "straightforward": {"separate_passes": True}},
                       batch_size=2, action_dim=2, repeats=1, device=torch.device("cpu"),
                       buf=buf)
    assert set(out) == {"fast", "straightforward"}
    (fast_ms, fast_gflop, _), (slow_ms, slow_gflop, _) = out["fast"], out["straightforward"]
    assert fast_ms > 0 and slow_ms > 0
    # Per sample the fast path encodes 4 online + 3 target frames; the straightforward one
    # encodes obs and next obs stacks (6 online, +3 for the actor on every other update)
    # plus the same 3 target frames: strictly more work, never the same count.
    assert slow_gflop > 1.1 * fast_gflop


def test_tune_layers_times_every_conv_call_of_an_update_and_recommends_valid_layers():
    from alda.agents import make
    from alda.agents.sac_alda import CONV_LAYER_NAMES
    from alda.config import parse_overrides
    from alda.perf.bench import tune_layers

    r = tune_layers("fp32", batch_size=2, action_dim=2, repeats=1)
    assert list(r["layers"]) == list(CONV_LAYER_NAMES)
    # Encoder layers run three times per update (online stack frames without gradient,
    # the newest frame with it, the target's next stack); decoder layers once.
    for name, v in r["layers"].items():
        assert v["calls"] == (3 if name.startswith("encoder") else 1), name
        assert v["nchw"] > 0 and v["channels_last"] > 0
    assert set(r["channels_last_layers"]) <= set(CONV_LAYER_NAMES)
    # The printed override is accepted as it is.
    [(key, value)] = parse_overrides([r["override"]], ["channels_last_layers"])
    assert key == "speed.channels_last_layers" and value == r["channels_last_layers"]
    make("alda", (9, 64, 64), 2, speed={"channels_last_layers": value})


@pytest.mark.slow
def test_release_like_variant_runs_the_same_update_in_a_default_allocator_process():
    from alda.perf.runtime import tune_allocator

    tune_allocator()
    buf = _filled_replay(action_dim=2, n=300)
    sf = {"separate_passes": True}
    out = time_updates({"straightforward": sf}, batch_size=2, action_dim=2, repeats=2,
                       device=torch.device("cpu"), buf=buf, default_allocator={"release": sf})
    assert set(out) == {"straightforward", "release"}
    # The child (it checks its allocator is at the defaults, or raises) counts exactly the
    # FLOPs of the same computation here: same update, another process.
    assert out["release"][0] > 0
    assert out["release"][1] == out["straightforward"][1]


def test_bf16_is_timed_only_where_native_or_asked(monkeypatch):
    import alda.perf.fastpath as fastpath
    from alda.perf.bench import bf16_timed, variants_for

    cpu = torch.device("cpu")
    monkeypatch.setattr(fastpath, "cpu_bf16_flags", lambda: ())  # emulated bf16
    timed, why = bf16_timed("auto", cpu)
    assert not timed and "no native bfloat16" in why
    assert bf16_timed("on", cpu) == (True, "--bf16 on")
    assert "bf16" not in variants_for("alda", bf16=timed)
    monkeypatch.setattr(fastpath, "cpu_bf16_flags", lambda: ("avx512_bf16",))
    assert bf16_timed("auto", cpu)[0] and not bf16_timed("off", cpu)[0]
    assert variants_for("alda", bf16=True)["bf16"] == {"agent": {},
                                                       "speed": {"precision": "bf16"}}
    # Every built-in agent's conv stacks run on the fast path: bf16 is timed for each.
    assert variants_for("sac_ae", bf16=True)["bf16"]["speed"] == {"precision": "bf16"}


def test_a_state_agent_is_timed_on_the_tasks_state_vector():
    from alda.perf.bench import bench_observation, variants_for

    assert bench_observation("repo_state", "cartpole-balance") == (5,)
    assert bench_observation("sac_state", "walker-walk") == (24,)
    assert bench_observation("sac", "cartpole-balance") == (9, 64, 64)
    buf = _filled_replay(action_dim=1, n=300, obs_shape=(5,))
    assert buf.sample(4).obs.shape == (4, 5)
    out = time_updates({"fp32": {"agent": {"hidden_dim": 16, "embedding_size": 16}}},
                       batch_size=4, action_dim=1, repeats=1, device=torch.device("cpu"),
                       buf=buf, agent_name="sac_state", obs_shape=(5,))
    ms, gflop, _ = out["fp32"]
    assert ms > 0 and gflop > 0
    # RePo's whole update takes the precision (its RSSM), so bf16 is timed for it; SAC on
    # states has neither conv stacks nor an autocast update.
    assert variants_for("repo_state", bf16=True)["bf16"]["speed"] == {"precision": "bf16"}
    assert "bf16" not in variants_for("sac_state", bf16=True)
