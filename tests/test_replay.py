"""The frame-once replay buffer: stacks, episode boundaries, wrap-around, size."""

import numpy as np
import pytest

from alda.replay import ReplayBuffer


def frame(v: int) -> np.ndarray:
    return np.full((3, 4, 4), v, dtype=np.uint8)


def stack(*vs: int) -> np.ndarray:
    return np.concatenate([frame(v) for v in vs])


def fill(buf: ReplayBuffer, episodes: list[int], start: int = 1) -> int:
    """Episodes of the given lengths; frame values count up from `start`."""
    v = start
    for length in episodes:
        buf.add_first(stack(v, v, v))
        for t in range(length):
            v += 1
            buf.add(np.full(2, t, np.float32), float(v), stack(v - 2, v - 1, v),
                    terminated=False)
        v += 1
    return v


def test_stacks_respect_episode_starts():
    buf = ReplayBuffer(100, (3, 4, 4), 2, frame_stack=3)
    fill(buf, [4, 3])
    # Episode 1 frames: 1..5 at positions 0..4; episode 2 frames 6..9 at 5..8.
    s = buf.stacks(np.array([0, 1, 2, 4, 5, 6]))[:, ::3, 0, 0]
    assert s.tolist() == [[1, 1, 1], [1, 1, 2], [1, 2, 3], [3, 4, 5], [6, 6, 6], [6, 6, 7]]


def test_sample_gives_consistent_obs_next_frame_and_transition():
    buf = ReplayBuffer(100, (3, 4, 4), 2, frame_stack=3, seed=1)
    fill(buf, [5, 5, 5])
    assert len(buf) == 15  # episode-final frames start no transition
    b = buf.sample(64)
    newest = b.obs[:, -3, 0, 0].numpy().astype(int)
    nxt = b.next_frame[:, 0, 0, 0].numpy().astype(int)
    assert np.all(nxt == newest + 1)  # the next frame follows the newest obs frame
    assert np.all(b.reward[:, 0].numpy() == nxt)  # reward stored with its transition
    next_obs = b.next_obs[:, ::3, 0, 0].numpy()
    assert np.all(next_obs[:, :2] == b.obs[:, 3::3, 0, 0].numpy())


def test_termination_vs_time_limit():
    buf = ReplayBuffer(10, (3, 4, 4), 1, frame_stack=1)
    buf.add_first(frame(0))
    buf.add(np.zeros(1), 0.0, frame(1), terminated=False)  # e.g. a time-limit end
    buf.add_first(frame(2))
    buf.add(np.zeros(1), 0.0, frame(3), terminated=True)
    assert buf.not_done[0] == 1.0 and buf.not_done[2] == 0.0


def test_wrap_around_never_samples_overwritten_stacks():
    buf = ReplayBuffer(12, (3, 4, 4), 2, frame_stack=3, seed=0)
    fill(buf, [6, 6, 6, 6])  # 28 frames through a 12-slot buffer
    for _ in range(20):
        b = buf.sample(32)
        frames = b.obs[:, ::3, 0, 0].numpy().astype(int)
        # Within a stack frames never decrease and step by at most one.
        assert np.all(np.diff(frames, axis=1) >= 0) and np.all(np.diff(frames, axis=1) <= 1)
        assert np.all(b.next_frame[:, 0, 0, 0].numpy() == frames[:, -1] + 1)
        assert frames.min() >= 28 - 12 + 1


def test_bytes_per_transition_within_budget():
    buf = ReplayBuffer(1000, (3, 64, 64), 6, frame_stack=3)
    assert buf.bytes_per_transition() <= 13_000
    # 1e6 transitions fit in about 13 GB
    assert buf.bytes_per_transition() * 1e6 < 13e9


def test_save_and_load_roundtrip(tmp_path):
    buf = ReplayBuffer(50, (3, 4, 4), 2, seed=3)
    fill(buf, [7, 7])
    buf.save(tmp_path / "b")
    other = ReplayBuffer(50, (3, 4, 4), 2, seed=99)
    other.load(tmp_path / "b")
    a, b = buf.sample(16), other.sample(16)  # same sampler state -> same batch
    assert np.array_equal(a.obs.numpy(), b.obs.numpy())
    # A larger buffer takes it while nothing has wrapped (an extended run), and samples
    # the same transitions.
    bigger = ReplayBuffer(80, (3, 4, 4), 2, seed=99)
    bigger.load(tmp_path / "b")
    other.load(tmp_path / "b")
    assert np.array_equal(bigger.sample(16).obs.numpy(), other.sample(16).obs.numpy())
    with pytest.raises(ValueError, match="does not fit"):
        ReplayBuffer(10, (3, 4, 4), 2).load(tmp_path / "b")  # 16 frames into 10 slots
    with pytest.raises(ValueError, match="does not fit"):
        ReplayBuffer(50, (3, 4, 4), 3).load(tmp_path / "b")  # another action size


def test_add_before_first_is_an_error():
    with pytest.raises(RuntimeError):
        ReplayBuffer(10, (3, 4, 4), 1).add(np.zeros(1), 0.0, frame(0), False)


def test_sequences_are_contiguous_and_flag_every_episode_start():
    # Episodes of 5 transitions (6 frames); each frame's pixels hold its stream position.
    buf = ReplayBuffer(40, (3, 2, 2), 1, 3, seed=0)
    pos, starts, ends = 0, set(), set()
    for _ in range(12):  # 72 frames through 40 slots: wraps around
        starts.add(pos)
        buf.add_first(np.full((9, 2, 2), pos % 256, np.uint8))
        pos += 1
        for t in range(5):
            buf.add(np.array([pos], np.float32), float(pos), np.full((9, 2, 2), pos % 256,
                                                                     np.uint8), t == 4)
            pos += 1
        ends.add(pos - 1)
    seq = buf.sample_sequences(64, 9)
    p = seq.frames[:, :, 0, 0, 0].numpy().astype(int)
    oldest = buf.total - buf.capacity
    assert (np.diff(p, axis=1) == 1).all() and p.min() >= oldest % 256
    # Reset flags exactly at reset frames, no transition at an episode's last frame: a
    # stretch runs into the next episode only through a flagged reset.
    assert np.array_equal(seq.is_first.numpy(), np.isin(p, list(starts)))
    assert np.array_equal(~seq.has_next.numpy(), np.isin(p, list(ends)))
    has = seq.has_next.numpy()
    terminal = np.isin(p, [e - 1 for e in ends])  # each episode ended by termination
    assert np.array_equal((seq.not_done.numpy() == 0)[has], terminal[has])
    # Action and reward at a frame are the ones that followed it.
    assert np.array_equal(seq.reward.numpy()[has], p[has] + 1)
    with pytest.raises(ValueError, match="sequence length 41"):
        buf.sample_sequences(2, 41)
