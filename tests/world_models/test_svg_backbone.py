from __future__ import annotations

import pytest
import torch

from rac_core.world_models.svg import PRESETS, SVG, SVGOptions, SVGSpec, make_spec, push_pull_inpaint

TINY = SVGOptions(channels=(4, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4)
W, H, T, N = 64, 48, 3, 4


def network(kind: str, seed: int = 0) -> SVG:
    torch.manual_seed(seed)
    return SVG(make_spec(kind, TINY, (W, H), 2)).eval()


def inputs(n: int = N, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(n, T + 1, 3, H, W, generator=g)
    actions = torch.randn(n, T, 2, generator=g)
    masks = torch.zeros(n, T + 1, H, W, dtype=torch.bool)
    for t in range(T + 1):  # a robot block moving right
        masks[:, t, 20:34, 4 + 6 * t : 16 + 6 * t] = True
    states = torch.rand(n, T + 1, 5, generator=g)
    return images, actions, masks, states


@pytest.mark.parametrize("kind", ["ra", "vf", "vf_state"])
def test_shapes_of_training_pass_and_rollout(kind: str) -> None:
    model = network(kind)
    images, actions, masks, states = inputs()
    out = model(images, actions, masks, states, generator=torch.Generator().manual_seed(0))
    assert out.predictions.shape == (N, T, 3, H, W)
    assert out.kl.shape == (N, T) and bool((out.kl >= 0).all())
    with torch.inference_mode():
        frames = model.rollout(images[:, 0], actions, masks, states)
    assert frames.shape == (N, T, 3, H, W)
    assert float(frames.min()) >= 0.0 and float(frames.max()) <= 1.0


def test_spatial_latent_is_6_by_8_for_both_presets() -> None:
    paper = make_spec("ra", SVGOptions(preset="paper"), (64, 48), 5)
    assert paper.latent_size == (6, 8) and not paper.space_to_depth
    assert (paper.g_dim, paper.z_dim, paper.in_channels, paper.cond_dim) == (256, 64, 5, 5 + 2 * 5)
    cpu = make_spec("ra", SVGOptions(), (64, 48), 2)
    assert cpu.latent_size == (6, 8) and cpu.space_to_depth
    model = SVG(make_spec("ra", TINY, (64, 48), 5))  # three levels after space-to-depth
    g, skips = model.encoder(torch.zeros(2, 5 * 4, 24, 32))
    assert g.shape == (2, 8, 6, 8) and [s.shape[-1] for s in skips] == [32, 16, 8]
    full = SVG(make_spec("ra", SVGOptions(channels=(4, 8, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4, space_to_depth=False), (64, 48), 5))
    g, skips = full.encoder(torch.zeros(2, 5, 48, 64))
    assert g.shape == (2, 8, 6, 8) and [s.shape[-1] for s in skips] == [64, 32, 16, 8]


@pytest.mark.parametrize("space_to_depth", [False, True])
def test_both_layouts_give_the_same_interface(space_to_depth: bool) -> None:
    torch.manual_seed(0)
    channels = (4, 8, 8) if space_to_depth else (4, 8, 8, 8)
    options = SVGOptions(channels=channels, g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4, space_to_depth=space_to_depth)
    model = SVG(make_spec("ra", options, (W, H), 2)).eval()
    images, actions, masks, states = inputs()
    out = model(images, actions, masks, states)
    with torch.inference_mode():
        frames = model.rollout(images[:, 0], actions, masks, states)
    assert out.predictions.shape == frames.shape == (N, T, 3, H, W)
    robot = masks[:, 1:].unsqueeze(2).expand_as(frames)
    assert float(frames[robot].abs().max()) == 0.0 and float(out.predictions.detach()[robot].abs().max()) == 0.0


def test_robot_aware_model_never_sees_robot_pixels() -> None:
    images, actions, masks, states = inputs()
    repainted = images.clone()
    repainted[:, 0].masked_fill_(masks[:, 0].unsqueeze(1), 0.123)  # a differently coloured robot
    ra, vf = network("ra"), network("vf")
    with torch.inference_mode():
        assert torch.equal(ra.rollout(images[:, 0], actions, masks, states), ra.rollout(repainted[:, 0], actions, masks, states))
        assert not torch.allclose(vf.rollout(images[:, 0], actions), vf.rollout(repainted[:, 0], actions))


def test_robot_aware_predictions_are_black_on_future_robot_pixels() -> None:
    images, actions, masks, states = inputs()
    with torch.inference_mode():
        frames = network("ra").rollout(images[:, 0], actions, masks, states)
    robot = masks[:, 1:].unsqueeze(2).expand_as(frames)
    assert float(frames[robot].abs().max()) == 0.0
    assert float(frames[~robot].abs().max()) > 0.0


def test_posterior_encodes_the_target_frame() -> None:
    model = network("ra")
    images, actions, masks, states = inputs()
    images.requires_grad_(True)
    out = model(images, actions, masks, states, generator=torch.Generator().manual_seed(3))
    (grad,) = torch.autograd.grad(out.predictions[:, 0].sum(), images)
    # The first prediction's only path to frame 1 (its target) is the posterior.
    world = ~masks[:, 1].unsqueeze(1).expand(-1, 3, -1, -1)
    assert float(grad[:, 1][world].abs().sum()) > 0.0
    assert float(grad[:, 1][~world].abs().sum()) == 0.0  # robot pixels of the target are masked out
    assert float(grad[:, 2:].abs().sum()) == 0.0


def test_scheduled_sampling_chooses_ground_truth_or_own_prediction_per_sample() -> None:
    model = network("vf")
    images, actions, _, _ = inputs()
    teacher = torch.zeros(N, T, dtype=torch.bool)
    teacher[0] = True  # sample 0 always sees ground truth, the others their own predictions

    def predictions(mask: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return model(images, actions, teacher=mask, generator=torch.Generator().manual_seed(0)).predictions

    mixed, forced, own = predictions(teacher), predictions(torch.ones_like(teacher)), predictions(torch.zeros_like(teacher))
    assert not torch.allclose(forced[:, 1:], own[:, 1:])
    assert torch.allclose(forced[:, 0], own[:, 0])  # the first input is always the ground truth
    assert torch.allclose(mixed[0], forced[0], atol=1e-6)
    assert torch.allclose(mixed[1:], own[1:], atol=1e-6)


def test_rollout_is_batched_without_crosstalk_and_broadcasts_the_start() -> None:
    model = network("ra")
    images, actions, masks, states = inputs()
    start = images[:1, 0]
    with torch.inference_mode():
        batched = model.rollout(start, actions, masks, states)
        single = torch.cat([model.rollout(start, actions[i : i + 1], masks[i : i + 1], states[i : i + 1]) for i in range(N)])
    assert torch.allclose(batched, single, atol=1e-5)


def test_prior_mean_is_deterministic_and_sampling_is_not() -> None:
    model = network("vf_state")
    images, actions, _, states = inputs()
    with torch.inference_mode():
        first = model.rollout(images[:, 0], actions, states=states)
        again = model.rollout(images[:, 0], actions, states=states)
        s1 = model.rollout(images[:, 0], actions, states=states, sample=True, generator=torch.Generator().manual_seed(1))
        s2 = model.rollout(images[:, 0], actions, states=states, sample=True, generator=torch.Generator().manual_seed(2))
        s1_again = model.rollout(images[:, 0], actions, states=states, sample=True, generator=torch.Generator().manual_seed(1))
    assert torch.equal(first, again)
    assert not torch.allclose(s1, s2)
    assert torch.equal(s1, s1_again)


def test_inputs_are_checked_with_clear_errors() -> None:
    model = network("ra")
    images, actions, masks, states = inputs()
    with pytest.raises(ValueError, match=r"masks \[N, T\+1, H, W\]"):
        model.rollout(images[:, 0], actions)
    with pytest.raises(ValueError, match=r"actions must be \[N, T, 2\]"):
        model.rollout(images[:, 0], actions[..., :1], masks, states)
    with pytest.raises(ValueError, match=r"states \[N, T\+1, 5\]"):
        model.rollout(images[:, 0], actions, masks, states[:, :-1])


def test_spec_validation_and_round_trip() -> None:
    with pytest.raises(ValueError, match="60x45 is not divisible by 8"):
        make_spec("ra", TINY, (60, 45), 2)
    with pytest.raises(ValueError, match="unknown learned world model kind 'nope'"):
        make_spec("nope", TINY, (64, 48), 2)
    spec = make_spec("vf_state", TINY, (64, 48), 5)
    assert SVGSpec.from_dict(spec.to_dict()) == spec
    assert spec.state_dim == 5 and not spec.robot_aware


def test_inpaint_hidden_keeps_visible_pixels_and_takes_the_nearest_colour_for_a_hole() -> None:
    image = torch.zeros(1, 3, H, W)
    image[..., : W // 2] = 0.2  # left half dark, right half light
    image[..., W // 2 :] = 0.9
    keep = torch.ones(1, 1, H, W)
    keep[..., 10:38, 20:44] = 0  # a hole across the boundary
    filled = push_pull_inpaint(image, keep)
    assert torch.equal(filled * keep, image * keep)
    assert abs(float(filled[0, 0, 24, 21]) - 0.2) < 0.05 and abs(float(filled[0, 0, 24, 42]) - 0.9) < 0.05
    uniform = torch.full((2, 3, H, W), 0.6)
    assert torch.allclose(push_pull_inpaint(uniform, keep.expand(2, -1, -1, -1)), uniform, atol=1e-5)
    assert float(push_pull_inpaint(uniform, torch.zeros(2, 1, H, W)).abs().max()) == 0.0  # nothing visible: nothing to copy


@pytest.mark.parametrize("space_to_depth", [False, True])
def test_inpaint_hidden_gives_uncovered_pixels_their_surroundings(space_to_depth: bool) -> None:
    """With the decoder's alpha shut (copy the previous frame), what the moving robot uncovers is
    black without the option and the table's colour with it; robot pixels stay black either way."""
    images, actions, masks, states = inputs()
    images[:] = 0.6  # an empty uniform table
    uncovered = masks[:, 0] & ~masks[:, 1]
    for fill in (False, True):
        torch.manual_seed(0)
        options = SVGOptions(channels=(4, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4, space_to_depth=space_to_depth, inpaint_hidden=fill)
        model = SVG(make_spec("ra", options, (W, H), 2)).eval()
        k = model.spec.subpixels
        with torch.no_grad():
            model.decoder.out.weight.zero_()
            model.decoder.out.bias[3 * k :] = -30.0  # alpha = 0: every pixel copies the (filled) previous frame
            frames = model.rollout(images[:, 0], actions, masks, states)
        first = frames[:, 0, 0]
        assert float(first[masks[:, 1]].abs().max()) == 0.0
        expected = 0.6 if fill else 0.0
        assert torch.allclose(first[uncovered], torch.full_like(first[uncovered], expected), atol=1e-4)


def test_inpaint_hidden_is_robot_aware_only_and_old_specs_load_without_it() -> None:
    assert make_spec("ra", SVGOptions(inpaint_hidden=True), (W, H), 2).inpaint_hidden
    assert not make_spec("vf_state", SVGOptions(inpaint_hidden=True), (W, H), 2).inpaint_hidden
    with pytest.raises(ValueError, match="inpaint_hidden needs a robot-aware spec"):
        SVGSpec(**{**make_spec("vf", TINY, (W, H), 2).to_dict(), "inpaint_hidden": True})
    old = make_spec("ra", TINY, (W, H), 2).to_dict()
    del old["inpaint_hidden"]  # a checkpoint written before the option
    assert SVGSpec.from_dict(old).inpaint_hidden is False
    with pytest.raises(ValueError, match="missing"):
        SVGSpec.from_dict({k: v for k, v in old.items() if k != "g_dim"})


def test_mask_margin_grows_the_robot_for_inputs_and_predictions() -> None:
    images, actions, masks, states = inputs()
    options = SVGOptions(channels=(4, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4, mask_margin=2)
    torch.manual_seed(0)
    model = SVG(make_spec("ra", options, (W, H), 2)).eval()
    grown = model.robot_masks(masks)
    assert grown[0, 0, 18:36, 2:18].all() and not grown[0, 0, 17].any() and not grown[0, 0, :, 19:].any()
    with torch.inference_mode():
        frames = model.rollout(images[:, 0], actions, masks, states)
        repainted = images[:, 0].clone()
        repainted[:, :, 18:36, 2] = 0.5  # inside the margin: the model must not see it
        assert torch.equal(frames, model.rollout(repainted, actions, masks, states))
    assert float(frames.permute(0, 1, 3, 4, 2)[grown[:, 1:]].abs().max()) == 0.0
    assert torch.equal(network("ra").robot_masks(masks), masks)  # margin 0: as given
    assert make_spec("vf", options, (W, H), 2).mask_margin == 0
    with pytest.raises(ValueError, match="mask_margin must be 0-8 pixels and needs a robot-aware spec"):
        SVGSpec(**{**make_spec("vf", TINY, (W, H), 2).to_dict(), "mask_margin": 1})


def test_cpu_preset_is_small_and_paper_preset_matches_the_paper() -> None:
    cpu = SVG(make_spec("ra", SVGOptions(), (64, 48), 2))
    params = sum(p.numel() for p in cpu.parameters())
    assert 100_000 < params < 600_000, params
    assert PRESETS["paper"]["g_dim"] == 256 and PRESETS["paper"]["z_dim"] == 64
    overridden = SVGOptions(preset="paper", z_dim=32).sizes()
    assert overridden["z_dim"] == 32 and overridden["g_dim"] == 256


@pytest.mark.parametrize("space_to_depth", [False, True])
def test_world_memory_fills_the_pixels_a_prediction_uncovers(space_to_depth: bool) -> None:
    """Pixels robot in a step's input and world in its prediction take the remembered colour where
    one is known; every other pixel is the plain rollout's."""
    images, actions, masks, states = inputs()
    torch.manual_seed(0)
    options = SVGOptions(channels=(4, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4, space_to_depth=space_to_depth)
    model = SVG(make_spec("ra", options, (W, H), 2)).eval()
    colours = torch.rand(N, 3, H, W, generator=torch.Generator().manual_seed(5))
    known = torch.ones(N, H, W, dtype=torch.bool)
    known[:, :, :7] = False  # the left part of the first step's uncovered strip was never seen
    with torch.no_grad():
        plain = model.rollout(images[:, 0], actions, masks, states)
        filled = model.rollout(images[:, 0], actions, masks, states, memory=(colours, known))
    uncovered = masks[:, 0] & ~masks[:, 1]
    first, expected = filled[:, 0].permute(0, 2, 3, 1), colours.permute(0, 2, 3, 1)
    assert torch.allclose(first[uncovered & known], expected[uncovered & known])
    assert torch.equal(first[~(uncovered & known)], plain[:, 0].permute(0, 2, 3, 1)[~(uncovered & known)])
    assert bool((uncovered & known).any()) and bool((uncovered & ~known).any())
    later = masks[:, 1] & ~masks[:, 2] & known
    assert torch.allclose(filled[:, 1].permute(0, 2, 3, 1)[later], expected[later])
    with torch.no_grad():  # a memory of one row is broadcast over the batch
        one = model.rollout(images[:, 0], actions, masks, states, memory=(colours[:1].expand(N, -1, -1, -1), known[:1].expand(N, -1, -1)))
        broadcast = model.rollout(images[:, 0], actions, masks, states, memory=(colours[:1], known[:1]))
    assert torch.allclose(one, broadcast)


def test_world_memory_needs_a_robot_aware_model_and_its_image_size() -> None:
    images, actions, masks, states = inputs()
    memory = (torch.zeros(N, 3, H, W), torch.zeros(N, H, W, dtype=torch.bool))
    with pytest.raises(ValueError, match="robot-aware"):
        network("vf_state").rollout(images[:, 0], actions, None, states, memory=memory)
    with pytest.raises(ValueError, match=r"colours \[N, 3, 48, 64\]"):
        network("ra").rollout(images[:, 0], actions, masks, states, memory=(memory[0][..., :32], memory[1]))
