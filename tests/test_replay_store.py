"""alda.run.replay_chunks: the replay written once, in checksummed chunks, and read back into
exactly the buffer that was saved."""

import numpy as np
import pytest

from alda.replay import ReplayBuffer
from alda.run.replay_chunks import DamagedChunk, ReplayStore

FRAME = (3, 8, 8)


def fill(buf: ReplayBuffer, rng: np.random.Generator, steps: int, episode: int = 7) -> None:
    """`steps` transitions in episodes of `episode` steps (the last frame of each has no
    transition), random frames, actions and rewards."""
    for _ in range(steps):
        if buf.total == 0 or buf.episode_step[(buf.total - 1) % buf.capacity] >= episode:
            buf.add_first(rng.integers(0, 256, (9, *FRAME[1:]), dtype=np.uint8))
        buf.add(rng.uniform(-1, 1, 2).astype(np.float32), float(rng.normal()),
                rng.integers(0, 256, (9, *FRAME[1:]), dtype=np.uint8), bool(rng.random() < 0.05))


def same_buffer(a: ReplayBuffer, b: ReplayBuffer) -> None:
    """Every live slot equal, the same counters and sampler: the next samples agree."""
    assert a.total == b.total
    n = min(a.total, a.capacity)
    live = np.arange(a.total - n, a.total) % a.capacity
    for name in ("frames", "actions", "rewards", "not_done", "episode_step", "has_next"):
        assert np.array_equal(getattr(a, name)[live], getattr(b, name)[live]), name
    for _ in range(3):
        x, y = a.sample(16), b.sample(16)
        for field in ("obs", "next_frame", "action", "reward", "not_done"):
            assert np.array_equal(getattr(x, field).numpy(), getattr(y, field).numpy()), field


def test_each_sync_writes_only_what_is_new_and_load_rebuilds_the_buffer(tmp_path):
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(1000, FRAME, 2, seed=3)
    store = ReplayStore(tmp_path)
    written = []
    previous = None
    for _ in range(4):
        fill(buf, rng, 50)
        manifest = store.sync(buf)
        written.append(store.new_bytes(manifest, previous))
        previous = manifest
    # Every sync wrote one chunk of about 50 positions (plus the one it carries again):
    # flat, where a full copy grows with the buffer.
    assert len(manifest["chunks"]) == 4
    assert max(written) - min(written) < 0.1 * min(written)
    per_position = buf.bytes_per_transition()
    assert written[-1] < 53 * per_position + 2000  # npy headers
    # Chunks overlap by the one position whose transition was still open.
    starts = [c["start"] for c in manifest["chunks"]]
    ends = [c["end"] for c in manifest["chunks"]]
    assert starts[1:] == [e - 1 for e in ends[:-1]] and ends[-1] == buf.total

    other = ReplayBuffer(1000, FRAME, 2, seed=99)
    ReplayStore(tmp_path).load(manifest, other)
    same_buffer(buf, other)


def test_a_sync_with_nothing_new_writes_nothing(tmp_path):
    buf = ReplayBuffer(100, FRAME, 2)
    fill(buf, np.random.default_rng(1), 10)
    store = ReplayStore(tmp_path)
    first = store.sync(buf)
    second = store.sync(buf)
    assert store.new_bytes(second, first) == 0 and first["chunks"] == second["chunks"]


def test_wrap_around_drops_dead_chunks_and_still_rebuilds_exactly(tmp_path):
    rng = np.random.default_rng(2)
    buf = ReplayBuffer(60, FRAME, 2, seed=5)
    store = ReplayStore(tmp_path)
    manifests = []
    for _ in range(8):  # 8 x 25 positions through a 60-slot buffer
        fill(buf, rng, 25)
        manifests.append(store.sync(buf))
    last = manifests[-1]
    oldest = buf.total - buf.capacity
    # Only chunks still holding live positions are listed, and they cover them all.
    assert all(c["end"] > oldest for c in last["chunks"])
    assert last["chunks"][0]["start"] <= oldest
    store.collect_garbage([last])
    on_disk = sorted(p.name for p in tmp_path.iterdir())
    assert on_disk == sorted(c["file"] for c in last["chunks"])
    other = ReplayBuffer(60, FRAME, 2, seed=0)
    ReplayStore(tmp_path).load(last, other)
    same_buffer(buf, other)


def test_more_new_positions_than_the_buffer_holds_write_one_buffer_full(tmp_path):
    rng = np.random.default_rng(3)
    buf = ReplayBuffer(30, FRAME, 2, seed=1)
    store = ReplayStore(tmp_path)
    fill(buf, rng, 100)
    manifest = store.sync(buf)
    assert [(c["start"], c["end"]) for c in manifest["chunks"]] == [(buf.total - 30, buf.total)]
    other = ReplayBuffer(30, FRAME, 2, seed=0)
    ReplayStore(tmp_path).load(manifest, other)
    same_buffer(buf, other)


def test_a_damaged_or_truncated_chunk_is_named(tmp_path):
    buf = ReplayBuffer(100, FRAME, 2)
    fill(buf, np.random.default_rng(4), 20)
    store = ReplayStore(tmp_path)
    manifest = store.sync(buf)
    chunk = tmp_path / manifest["chunks"][0]["file"]
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0xFF
    chunk.write_bytes(bytes(data))
    with pytest.raises(DamagedChunk, match=f"{chunk.name} is damaged"):
        store.load(manifest, ReplayBuffer(100, FRAME, 2))
    chunk.write_bytes(bytes(data[:100]))
    with pytest.raises(DamagedChunk, match="truncated: 100 bytes"):
        store.verify(manifest)
    chunk.unlink()
    with pytest.raises(DamagedChunk, match="cannot be read"):
        store.verify(manifest)


def test_a_buffer_that_would_need_lost_positions_is_refused(tmp_path):
    buf = ReplayBuffer(30, FRAME, 2)
    fill(buf, np.random.default_rng(5), 60)
    manifest = ReplayStore(tmp_path).sync(buf)
    # A larger buffer would want positions the wrapped one already overwrote.
    with pytest.raises(Exception, match="does not fit this run's"):
        ReplayStore(tmp_path).load(manifest, ReplayBuffer(100, FRAME, 2))
    with pytest.raises(Exception, match="does not fit this run's"):
        ReplayStore(tmp_path).load(manifest, ReplayBuffer(30, FRAME, 3))


def test_garbage_collection_keeps_listed_chunks_and_removes_temporary_files(tmp_path):
    buf = ReplayBuffer(100, FRAME, 2)
    store = ReplayStore(tmp_path)
    fill(buf, np.random.default_rng(6), 10)
    kept = store.sync(buf)
    (tmp_path / "chunk_000000000010_000000000020.npy").write_bytes(b"orphan")
    (tmp_path / "chunk_x.npy.tmp").write_bytes(b"half")
    ReplayStore(tmp_path).collect_garbage([kept])
    assert sorted(p.name for p in tmp_path.iterdir()) == [kept["chunks"][0]["file"]]
