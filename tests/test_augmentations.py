"""SVEA's augmentations against hand-built references."""

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from alda.augmentations import Overlay, random_conv, random_resized_crop
from alda.errors import AldaError


def test_random_conv_is_one_kernel_per_sample_shared_by_its_frames():
    g = torch.Generator().manual_seed(0)
    frame = torch.randint(0, 256, (2, 3, 8, 8), generator=g, dtype=torch.uint8)
    obs = torch.cat([frame, frame, frame], dim=1)  # three identical frames per stack
    out = random_conv(obs, generator=torch.Generator().manual_seed(1))
    assert out.shape == (2, 9, 8, 8) and out.min() >= 0 and out.max() <= 255
    assert torch.allclose(out[:, :3], out[:, 3:6]) and torch.allclose(out[:, :3], out[:, 6:])
    # The reference: sample i's kernel, drawn in the same order, applied on its own.
    weights = torch.randn(2, 3, 3, 3, 3, generator=torch.Generator().manual_seed(1))
    for i in range(2):
        x = F.pad(frame[i:i + 1].float() / 255.0, (1, 1, 1, 1), mode="replicate")
        ref = torch.sigmoid(F.conv2d(x, weights[i])) * 255.0
        assert torch.allclose(out[i, :3], ref[0], atol=1e-4)
    assert not torch.allclose(out[0, :3], out[1, :3])


def test_overlay_blends_half_and_half_with_a_folder_image(tmp_path):
    from PIL import Image

    for i, colour in enumerate([(200, 0, 0), (0, 100, 50)]):
        Image.new("RGB", (20, 20), colour).save(tmp_path / f"img{i}.png")
    overlay = Overlay(tmp_path, image_size=8, seed=0)
    assert overlay.images.shape == (2, 3, 16, 16)  # kept at twice the size, to crop
    obs = torch.full((4, 9, 8, 8), 100, dtype=torch.uint8)
    out = overlay(obs)
    for stack in out:
        colour = stack[:3, 0, 0]
        assert any(torch.allclose(colour, 0.5 * 100 + 0.5 * torch.tensor(c, dtype=torch.float))
                   for c in [(200, 0, 0), (0, 100, 50)])
        assert torch.equal(stack[:3], stack[3:6])  # one image for the whole stack
    assert np.isclose(float(out.max()), 150.0)


def test_overlay_without_images_says_what_to_do(tmp_path):
    with pytest.raises(AldaError, match="agent.augmentation=conv"):
        Overlay(tmp_path / "missing", image_size=8)
    with pytest.raises(AldaError, match="no .jpg/.png images"):
        Overlay(tmp_path, image_size=8)


def test_random_resized_crop_of_the_whole_image_is_the_image():
    img = torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8)
    out = random_resized_crop(img, 16, scale=(1.0, 1.0), ratio=(1.0, 1.0))
    assert torch.allclose(out, img.float(), atol=1e-3)


def test_random_resized_crop_draws_crops_of_the_given_area():
    # Pixel value = 10 * column: a crop's columns are read back from its values.
    cols = (torch.arange(20) * 10).float()
    img = cols.expand(1, 3, 20, 20).to(torch.uint8).repeat(200, 1, 1, 1)
    g = torch.Generator().manual_seed(0)
    out = random_resized_crop(img, 8, g)
    assert out.shape == (200, 3, 8, 8) and out.min() >= 0 and out.max() <= 190
    spans = (out[:, 0, 0, -1] - out[:, 0, 0, 0]) / 10 + 1  # about the crop's width
    assert spans.min() >= 3 and spans.max() <= 20.5
    assert (spans < 10).any() and (spans > 14).any()  # small and large crops both drawn
    # The same generator seed draws the same crops.
    again = random_resized_crop(img, 8, torch.Generator().manual_seed(0))
    assert torch.equal(out, again)


def test_overlay_flips_about_half_of_its_draws(tmp_path):
    from PIL import Image

    left_dark = np.zeros((32, 32, 3), dtype=np.uint8)
    left_dark[:, 16:] = 255
    Image.fromarray(left_dark).save(tmp_path / "half.png")
    overlay = Overlay(tmp_path, image_size=16, seed=0, source_size=32)
    imgs = overlay.draw(400)
    left, right = imgs[:, 0, :, 0].mean(1), imgs[:, 0, :, -1].mean(1)
    kept, flipped = int((left < right - 50).sum()), int((left > right + 50).sum())
    assert kept > 40 and flipped > 40 and abs(kept - flipped) < 0.5 * (kept + flipped)
