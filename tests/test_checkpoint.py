"""Checkpoints: atomic, checksummed, and damaged files are refused with a clear error."""

import pytest
import torch

from alda.errors import AldaError
from alda.run.checkpoint_files import CheckpointDir, load_checkpoint, save_checkpoint


def test_roundtrip(tmp_path):
    p = save_checkpoint(tmp_path / "c.pt", {"x": torch.arange(5), "step": 3, "config": {}})
    state = load_checkpoint(p)
    assert state["step"] == 3 and torch.equal(state["x"], torch.arange(5))
    assert not list(tmp_path.glob("*.tmp"))  # nothing half-written left behind


def test_truncated_and_bit_flipped_files_are_refused(tmp_path):
    p = save_checkpoint(tmp_path / "c.pt", {"x": torch.randn(1000)})
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(AldaError, match="truncated"):
        load_checkpoint(p)
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0x01
    p.write_bytes(bytes(flipped))
    with pytest.raises(AldaError, match="corrupted"):
        load_checkpoint(p)


def test_missing_and_foreign_files(tmp_path):
    with pytest.raises(AldaError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(2)}, foreign)
    with pytest.raises(AldaError, match="not an alda checkpoint"):
        load_checkpoint(foreign)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"this is not a checkpoint")
    with pytest.raises(AldaError, match="not a readable alda checkpoint"):
        load_checkpoint(junk)


def test_latest_good_falls_back_past_a_damaged_newest(tmp_path, capsys):
    d = CheckpointDir(tmp_path, keep=3)
    for step in (10, 20, 30):
        d.save(step, {"step": step, "config": {}})
    newest = d.paths()[-1]
    newest.write_bytes(newest.read_bytes()[:-7])
    path, state = d.latest_good()
    assert state["step"] == 20 and path.name == "step_000000020.pt"
    assert "truncated" in capsys.readouterr().out


def test_keeps_only_the_newest(tmp_path):
    d = CheckpointDir(tmp_path, keep=2)
    for step in (1, 2, 3):
        d.save(step, {"step": step})
    assert [p.name for p in d.paths()] == ["step_000000002.pt", "step_000000003.pt"]
