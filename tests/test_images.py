"""Robot masks grown by a margin: the one dilation the world models and the evaluation share."""

from __future__ import annotations

import pytest
import torch

from rac_core.images import grow_masks


def test_masks_grow_by_a_square_neighbourhood_in_any_leading_shape() -> None:
    masks = torch.zeros(2, 3, 10, 12, dtype=torch.bool)
    masks[0, 1, 4, 5] = True
    grown = grow_masks(masks, 2)
    assert grown.shape == masks.shape and grown.dtype == torch.bool
    assert grown[0, 1, 2:7, 3:8].all() and int(grown.sum()) == 25
    assert torch.equal(grow_masks(masks.to(torch.uint8), 0), masks)
    with pytest.raises(ValueError, match=">= 0 pixels, got -1"):
        grow_masks(masks, -1)
