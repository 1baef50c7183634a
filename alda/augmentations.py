"""Image augmentations of the baselines that train on them (SVEA; Hansen et al. 2021, and
the DMControl Generalization Benchmark's `src/augmentations.py`, read for the
definitions). Frames are uint8 stacks (B, 3k, H, W); outputs are float in [0, 255].

- `random_conv`: one random 3x3 convolution per sample (every frame of a stack gets the
  same kernel), replicate padding, then a sigmoid back to image range. Needs no data.
- `Overlay`: each stack blended half and half with a natural image drawn from a folder
  (the paper uses Places365), the same image for every frame of a stack; every draw is
  a random resized crop (area 8-100%, aspect 3/4-4/3) and a random horizontal flip, as
  the benchmark's image loader (RandomResizedCrop, RandomHorizontalFlip) gives them.
- `random_shift`: replicate-pad by `pad` pixels and crop back at a random offset per
  sample (DrQ's shift, which the benchmark's SVEA applies to every sampled stack).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from alda.errors import AldaError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def random_conv(obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """A random 3x3 conv (weights N(0, 1), 3 -> 3 channels) per sample, sigmoid-squashed."""
    b, ck, h, w = obs.shape
    k = ck // 3
    weights = torch.randn(b, 3, 3, 3, 3, generator=generator, device=obs.device)
    x = obs.float().div(255.0).view(b, k, 3, h, w)
    # One grouped convolution: sample i's k frames use kernel i.
    x = x.reshape(1, b * k * 3, h, w)
    x = F.pad(x, (1, 1, 1, 1), mode="replicate")
    kernels = weights.repeat_interleave(k, dim=0).reshape(b * k * 3, 3, 3, 3)
    out = F.conv2d(x, kernels, groups=b * k)
    return torch.sigmoid(out).view(b, ck, h, w) * 255.0


def random_shift(obs: torch.Tensor, pad: int = 4,
                 generator: torch.Generator | None = None) -> torch.Tensor:
    """Each sample shifted by up to `pad` pixels in x and y (edges replicated)."""
    b, c, h, w = obs.shape
    x = F.pad(obs.float(), (pad, pad, pad, pad), mode="replicate")
    dx = torch.randint(0, 2 * pad + 1, (b,), generator=generator).tolist()
    dy = torch.randint(0, 2 * pad + 1, (b,), generator=generator).tolist()
    return torch.stack([x[i, :, dy[i]:dy[i] + h, dx[i]:dx[i] + w] for i in range(b)])


def random_resized_crop(images: torch.Tensor, size: int,
                        generator: torch.Generator | None = None,
                        scale: tuple[float, float] = (0.08, 1.0),
                        ratio: tuple[float, float] = (3 / 4, 4 / 3)) -> torch.Tensor:
    """Per image (B, 3, H, W) a random crop of `scale` of its area and aspect `ratio`,
    resized to `size` x `size` (bilinear, antialiased); torchvision's RandomResizedCrop
    sampling: ten tries, then the largest central crop within `ratio`. Float out."""
    b, _, h, w = images.shape
    log_ratio = (math.log(ratio[0]), math.log(ratio[1]))
    out = []
    for i in range(b):
        u = torch.rand(10, 2, generator=generator).tolist()
        box = None
        for s_u, r_u in u:
            area = h * w * (scale[0] + (scale[1] - scale[0]) * s_u)
            aspect = math.exp(log_ratio[0] + (log_ratio[1] - log_ratio[0]) * r_u)
            cw, ch = round(math.sqrt(area * aspect)), round(math.sqrt(area / aspect))
            if 0 < cw <= w and 0 < ch <= h:
                top = int(torch.randint(0, h - ch + 1, (1,), generator=generator))
                left = int(torch.randint(0, w - cw + 1, (1,), generator=generator))
                box = (top, left, ch, cw)
                break
        if box is None:  # the central crop closest to the image's own aspect
            aspect = w / h
            cw, ch = ((w, round(w / ratio[0])) if aspect < ratio[0] else
                      (round(h * ratio[1]), h) if aspect > ratio[1] else (w, h))
            cw, ch = min(cw, w), min(ch, h)
            box = ((h - ch) // 2, (w - cw) // 2, ch, cw)
        top, left, ch, cw = box
        crop = images[i:i + 1, :, top:top + ch, left:left + cw].float()
        out.append(F.interpolate(crop, size=(size, size), mode="bilinear",
                                 align_corners=False, antialias=True))
    return torch.cat(out).clamp_(0, 255)


class Overlay:
    """Blend stacks with images from a folder: out = 0.5 * frame + 0.5 * image, each
    image a fresh random resized crop, flipped horizontally with probability 0.5. The
    images are kept at `source_size` (default twice the frame size) to crop from."""

    def __init__(self, folder: str | Path, image_size: int, alpha: float = 0.5,
                 max_images: int = 10_000, seed: int = 0, source_size: int | None = None):
        folder = Path(folder).expanduser()
        if not folder.is_dir():
            raise AldaError(f"overlay image folder {str(folder)!r} does not exist; give a "
                            "folder of .jpg/.png images (the paper uses Places365) with "
                            "agent.overlay_images=PATH, or use agent.augmentation=conv, "
                            "which needs no data")
        files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise AldaError(f"overlay image folder {str(folder)!r} holds no .jpg/.png "
                            "images; use agent.augmentation=conv, which needs no data")
        rng = np.random.default_rng(seed)
        chosen = sorted(rng.choice(len(files), min(len(files), max_images), replace=False))
        self.image_size, self.source_size = image_size, source_size or 2 * image_size
        self.images = torch.from_numpy(np.stack(
            [_load_image(files[i], self.source_size) for i in chosen]))  # (N, 3, S, S) uint8
        self.alpha = alpha
        self.generator = torch.Generator().manual_seed(seed)

    def draw(self, n: int) -> torch.Tensor:
        """`n` augmented images (n, 3, image_size, image_size), float in [0, 255]."""
        idx = torch.randint(len(self.images), (n,), generator=self.generator)
        imgs = random_resized_crop(self.images[idx], self.image_size, self.generator)
        flip = torch.rand(n, generator=self.generator) < 0.5
        return torch.where(flip[:, None, None, None], imgs.flip(-1), imgs)

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        b, ck = obs.shape[:2]
        imgs = self.draw(b).to(obs.device).repeat(1, ck // 3, 1, 1)
        return (1 - self.alpha) * obs.float() + self.alpha * imgs


def _load_image(path: Path, size: int) -> np.ndarray:
    from PIL import Image  # Pillow comes with matplotlib

    try:
        with Image.open(path) as img:
            img = img.convert("RGB").resize((size, size), Image.BILINEAR)
            return np.asarray(img, dtype=np.uint8).transpose(2, 0, 1).copy()
    except Image.DecompressionBombError as exc:
        raise AldaError(f"cannot read overlay image {path}: it is too large to decode "
                        f"({str(exc).splitlines()[0]}); shrink it or remove it from the "
                        "folder") from None
    except MemoryError:
        raise AldaError(f"cannot read overlay image {path}: not enough memory to decode it; "
                        "shrink it or remove it from the folder") from None
    except Exception as exc:  # any decoding failure of Pillow's: one line naming the file
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise AldaError(f"cannot read overlay image {path}: {first} ({type(exc).__name__}); "
                        "replace it or remove it from the folder") from None
