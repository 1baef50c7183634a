"""The associative latent against hand-computed values and autograd."""

import math

import pytest
import torch

from alda import AssociativeLatent


def test_codebook_initialised_evenly_in_minus_one_one():
    lat = AssociativeLatent(3, 5, 100.0)
    assert lat.codebook.shape == (3, 5)
    assert torch.allclose(lat.codebook[1], torch.tensor([-1.0, -0.5, 0.0, 0.5, 1.0]))


def test_large_beta_equals_argmin_quantisation():
    torch.manual_seed(0)
    lat = AssociativeLatent(12, 12, beta=1e4)
    z = torch.empty(256, 12).uniform_(-1.2, 1.2)
    dist = (z.unsqueeze(-1) - lat.codebook.detach()).abs()
    nearest = lat.codebook.detach()[torch.arange(12), dist.argmin(-1)]
    # Away from the exact midpoints between two memories the softmax is one-hot.
    two = dist.topk(2, largest=False).values
    clear = (two[..., 1] - two[..., 0]) > 2e-3
    assert clear.float().mean() > 0.9
    assert torch.allclose(lat(z)[clear], nearest[clear], atol=1e-5)
    # And the blend error shrinks as beta grows.
    errors = [(AssociativeLatent(12, 12, b)(z) - nearest).abs().mean().item()
              for b in (10.0, 100.0, 1000.0)]
    assert errors[0] > errors[1] > errors[2]


def test_beta_one_gives_softmax_weighted_codebook_value():
    lat = AssociativeLatent(1, 3, beta=1.0)  # codebook (-1, 0, 1)
    z = torch.tensor([[0.25]])
    # distances 1.25, 0.25, 0.75 -> weights exp(-d) / sum
    w = [math.exp(-1.25), math.exp(-0.25), math.exp(-0.75)]
    expected = (-1 * w[0] + 0 * w[1] + 1 * w[2]) / sum(w)
    assert lat(z).item() == pytest.approx(expected, abs=1e-6)
    assert lat.weights(z)[0, 0].tolist() == pytest.approx([x / sum(w) for x in w], abs=1e-6)


def test_out_of_distribution_output_maps_onto_codebook_values():
    lat = AssociativeLatent(2, 12, beta=100.0)
    z = torch.tensor([[7.5, -3.0]])  # far outside the codebook's [-1, 1]
    assert torch.allclose(lat(z), torch.tensor([[1.0, -1.0]]), atol=1e-5)


def test_association_reads_detached_input_but_trains_codebook():
    lat = AssociativeLatent(4, 6, beta=2.0)
    z = torch.randn(8, 4, requires_grad=True)
    lat(z).sum().backward()
    assert z.grad is None
    assert lat.codebook.grad is not None and lat.codebook.grad.abs().sum() > 0


def test_straight_through_passes_reconstruction_gradient_to_encoder():
    lat = AssociativeLatent(4, 6, beta=100.0)
    z = torch.randn(8, 4, requires_grad=True)
    z_d = lat(z)
    z_hat = lat.straight_through(z, z_d)
    assert torch.allclose(z_hat, z_d, atol=1e-6)  # forward value is the associated one
    weights = torch.randn(4)
    (z_hat * weights).sum().backward()
    # d/dz of sum(w * z_hat) is exactly w: the gradient is copied straight to z.
    assert torch.allclose(z.grad, weights.expand(8, 4))
    assert lat.codebook.grad is None


def test_rejects_bad_arguments():
    with pytest.raises(ValueError):
        AssociativeLatent(12, 12, beta=0)
    with pytest.raises(ValueError):
        AssociativeLatent(12, 12)(torch.zeros(3, 5))
