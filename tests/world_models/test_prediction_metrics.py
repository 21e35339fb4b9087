from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rac_core.eval.metrics import PSNR_CAP_DB, prediction_metrics, psnr, ssim, ssim_map, zeroed_psnr, zeroed_ssim

H, W = 48, 64


def images(seed: int = 0, n: int = 2) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    smooth = torch.nn.functional.interpolate(torch.rand(n, 3, 6, 8, generator=g), size=(H, W), mode="bilinear", align_corners=False)
    return (0.2 + 0.6 * smooth).clamp(0, 1)


def robot(n: int = 2) -> torch.Tensor:
    mask = torch.zeros(n, H, W, dtype=torch.bool)
    mask[:, 10:40, 20:44] = True
    return mask


def test_identical_images_score_the_cap_and_one() -> None:
    x = images()
    assert torch.equal(psnr(x, x), torch.full((2,), PSNR_CAP_DB, dtype=torch.float64))
    assert torch.allclose(ssim(x, x), torch.ones(2, dtype=torch.float64))
    assert torch.allclose(ssim(x, x, robot()), torch.ones(2, dtype=torch.float64))


def test_known_mse_gives_known_psnr() -> None:
    x = images()
    assert torch.allclose(psnr(x + 0.1, x), torch.full((2,), 20.0, dtype=torch.float64))
    assert torch.allclose(psnr(x + 0.01, x), torch.full((2,), 40.0, dtype=torch.float64))
    # Error only on world pixels, garbage on the robot: world PSNR sees exactly the world's MSE.
    mask = robot()
    y = torch.where(mask.unsqueeze(1), torch.rand_like(x), x + 0.1)
    assert torch.allclose(psnr(y, x, mask), torch.full((2,), 20.0, dtype=torch.float64))


def test_robot_pixels_do_not_change_world_metrics_but_change_full_image_ones() -> None:
    target, mask = images(0), robot()
    prediction = images(1)
    repainted = torch.where(mask.unsqueeze(1), torch.rand_like(prediction), prediction)
    for world in (psnr, ssim):
        assert torch.allclose(world(prediction, target, mask), world(repainted, target, mask), atol=1e-12)
        assert not torch.allclose(world(prediction, target), world(repainted, target))
    for zeroed in (zeroed_psnr, zeroed_ssim):
        assert torch.allclose(zeroed(prediction, target, mask), zeroed(repainted, target, mask), atol=1e-12)


def test_zeroed_variant_inflates_scores_by_counting_the_robot_as_perfect() -> None:
    target, mask = images(0), robot()
    prediction = (target + 0.05 * torch.randn(target.shape, generator=torch.Generator().manual_seed(4))).clamp(0, 1)
    world_psnr, paper_psnr = psnr(prediction, target, mask), zeroed_psnr(prediction, target, mask)
    share = float(mask[0].float().mean())  # the robot covers `share` of the image
    # Zeroing makes the robot's MSE 0: the paper's MSE is the world's scaled by (1 - share).
    assert torch.allclose(paper_psnr - world_psnr, torch.full((2,), -10 * math.log10(1 - share), dtype=torch.float64))
    assert bool((zeroed_ssim(prediction, target, mask) > ssim(prediction, target, mask)).all())


def test_ssim_map_matches_scikit_image_away_from_the_border() -> None:
    from skimage.metrics import structural_similarity

    x, y = images(0, 1)[0], images(1, 1)[0]
    _, reference = structural_similarity(
        x.permute(1, 2, 0).numpy().astype(np.float64),
        y.permute(1, 2, 0).numpy().astype(np.float64),
        gaussian_weights=True,
        sigma=1.5,
        use_sample_covariance=False,
        data_range=1.0,
        channel_axis=2,
        full=True,
    )
    ours = ssim_map(x, y).numpy()
    # Where the 11 x 11 window lies inside the image both are the textbook SSIM; borders differ by design.
    assert np.abs(ours[5:-5, 5:-5] - reference.mean(-1)[5:-5, 5:-5]).max() < 1e-9
    assert abs(float(ssim(x, y)) - float(ssim_map(x, y).mean())) < 1e-12


def test_image_without_world_pixels_scores_nan() -> None:
    x = images()
    everything = torch.ones(2, H, W, dtype=torch.bool)
    assert bool(psnr(x, x + 0.1, everything).isnan().all())
    assert bool(ssim(x, x + 0.1, everything).isnan().all())


def test_prediction_metrics_average_over_steps() -> None:
    target = images(0, 6).view(2, 3, 3, H, W)
    offsets = torch.tensor([0.1, 0.01, 0.001]).view(1, 3, 1, 1, 1)  # 20, 40 and 60 dB
    masks = robot(6).view(2, 3, H, W)
    scores = prediction_metrics(target + offsets, target, masks)
    assert set(scores) == {"world_psnr", "world_ssim", "zeroed_psnr", "zeroed_ssim"}
    assert torch.allclose(scores["world_psnr"], torch.full((2,), 40.0, dtype=torch.float64))
    assert scores["world_ssim"].shape == (2,)
    with pytest.raises(ValueError, match=r"\[N, T, 3, H, W\]"):
        prediction_metrics(target[0], target[0], masks[0])
