import math

import pytest
import torch
from torch import nn

from mavp.policy.act import ACT, ACTConfig
from mavp.policy.dropout import FastDropout, fast_dropout
from mavp.policy.encoder import EncoderConfig, ObservationEncoder


@pytest.mark.parametrize("p", [0.1, 0.5, 0.9])
def test_keeps_each_element_with_probability_one_minus_p_and_keeps_the_mean(p):
    torch.manual_seed(0)
    n = 200_000
    y = FastDropout(p).train()(torch.ones(n))
    kept = (y != 0).double().mean().item()
    assert abs(kept - (1 - p)) < 5 * math.sqrt(p * (1 - p) / n)  # 5 sigma of a binomial
    assert torch.all((y == 0) | torch.isclose(y, torch.tensor(1 / (1 - p))))
    assert abs(y.double().mean().item() - 1.0) < 5 * math.sqrt(p / (1 - p) / n)


def test_masks_of_neighbouring_elements_are_independent():
    """Four elements share one 64-bit draw: their masks must still be independent."""
    torch.manual_seed(1)
    keep = FastDropout(0.5).train()(torch.ones(400_000)).ne(0).view(-1, 4).double()
    both = (keep[:, 0] * keep[:, 3]).mean().item()
    assert abs(both - 0.25) < 0.005
    odd = keep.shape[0] * 4 + 3  # a length that is no multiple of four
    assert FastDropout(0.5).train()(torch.ones(odd)).shape == (odd,)


def test_identity_in_eval_mode_and_at_zero_and_the_gradient_follows_the_mask():
    x = torch.randn(3, 5, 7)
    assert torch.equal(FastDropout(0.3).eval()(x), x)
    assert torch.equal(FastDropout(0.0).train()(x), x)
    x = x.requires_grad_()
    torch.manual_seed(2)
    y = FastDropout(0.3).train()(x)
    y.sum().backward()
    scale = 1 / 0.7
    assert torch.allclose(x.grad, (y != 0).float() * scale)
    assert torch.allclose(y, x.detach() * x.grad)


def test_seeded_masks_repeat_and_a_bf16_input_stays_bf16():
    d = FastDropout(0.2).train()
    torch.manual_seed(3)
    a = d(torch.ones(1000))
    torch.manual_seed(3)
    assert torch.equal(a, d(torch.ones(1000)))
    assert d(torch.ones(10, dtype=torch.bfloat16)).dtype == torch.bfloat16


def test_bad_probability_is_a_clear_error():
    for p in (-0.1, 1.0, 1.5):
        with pytest.raises(ValueError, match="dropout probability"):
            FastDropout(p)


def test_the_swap_keeps_the_state_dict_and_act_trains_with_it():
    layer = nn.TransformerEncoderLayer(32, 2, 64, 0.1, batch_first=True)
    keys = list(layer.state_dict())
    fast_dropout(layer)
    assert list(layer.state_dict()) == keys
    assert not any(type(m) is nn.Dropout for m in layer.modules())
    assert sum(isinstance(m, FastDropout) for m in layer.modules()) == 3

    enc = ObservationEncoder(EncoderConfig(cameras=("head_left",), image_size=(32, 16), channels=(8, 8), groups=4),
                             32, state_dim=18, pose_dim=0)
    model = ACT(ACTConfig(d_model=32, n_heads=2, ff_dim=64, chunk_size=4), enc, state_dim=18, action_dim=20)
    assert not any(type(m) is nn.Dropout for m in model.modules())
    assert all(m.p == 0.1 for m in model.modules() if isinstance(m, FastDropout))
    torch.manual_seed(4)
    batch = {"images": torch.rand(2, 1, 3, 16, 32), "state": torch.randn(2, 18), "action": torch.randn(2, 4, 20)}
    model.train()
    model.compute_loss(batch)["loss"].backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
