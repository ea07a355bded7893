"""The residual dropout: torch's distribution (drop rate, scale, independence) from a cheaper mask."""
from __future__ import annotations

import pytest
import torch

from generalist.dropout import Dropout, dropout, keep_mask

N = 1 << 20


def test_the_drop_rate_is_p_and_neighbouring_elements_are_independent() -> None:
    """Four elements share one random word: each must still drop with probability p, and any
    two of them together with probability p^2 (five binomial standard deviations allowed)."""
    torch.manual_seed(0)
    p = 0.1
    keep, scale = keep_mask(torch.Size([N // 4, 4]), p, torch.device("cpu"))
    dropped = ~keep
    assert dropped.dtype == torch.bool and dropped.shape == (N // 4, 4)
    for column in range(4):  # each position within a word
        assert abs(dropped[:, column].float().mean().item() - p) < 5 * (p * (1 - p) * 4 / N) ** 0.5
    both = p * p
    for a, b in ((0, 1), (1, 2), (2, 3), (0, 3)):  # pairs drawn from one word
        rate = (dropped[:, a] & dropped[:, b]).float().mean().item()
        assert abs(rate - both) < 5 * (both * (1 - both) * 4 / N) ** 0.5
    assert scale == pytest.approx(1 / (1 - round(p * 65536) / 65536), rel=0, abs=1e-12)


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_kept_values_are_scaled_and_the_gradient_is_the_same_mask(dtype) -> None:
    torch.manual_seed(1)
    x = torch.randn(256, 64, dtype=dtype, requires_grad=True)
    out = dropout(x, 0.25)
    assert out.dtype == dtype
    kept = out != 0
    scale = 65536 / (65536 - 16384)
    torch.testing.assert_close(out[kept], (x * scale)[kept])
    assert 0.7 < kept.float().mean().item() < 0.8
    out.sum().backward()
    torch.testing.assert_close(x.grad, kept.to(dtype) * scale)


def test_the_expectation_is_the_input() -> None:
    torch.manual_seed(2)
    ones = torch.ones(N)
    assert dropout(ones, 0.1).mean().item() == pytest.approx(1.0, abs=5 * (0.1 / 0.9 / N) ** 0.5)


def test_identity_outside_training_and_at_zero_and_seeded_draws_repeat() -> None:
    x = torch.randn(64, 32)
    module = Dropout(0.1).eval()
    assert module(x) is x and dropout(x, 0.0) is x
    module.train()
    torch.manual_seed(3)
    first = module(x)
    torch.manual_seed(3)
    torch.testing.assert_close(module(x), first)
    assert not torch.equal(module(x), first)  # the generator moved on


def test_a_probability_outside_zero_to_one_is_refused() -> None:
    with pytest.raises(ValueError, match="dropout probability must be in"):
        Dropout(1.0)
    with pytest.raises(ValueError, match="dropout probability must be in"):
        dropout(torch.ones(3), -0.1)
