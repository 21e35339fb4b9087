"""The SVG-LP backbone extended to actions, robot states and robot masks.

One network serves the three learned world-model kinds; they differ only in what the encoder and
the frame predictor see (:data:`VARIANTS`):

* ``ra`` (robot-aware): the encoder reads 5 channels, the RGB image with its robot pixels zeroed,
  the current robot mask and the future robot mask; the current and future end-effector states and
  the action are tiled on the spatial latent; every prediction has its future robot pixels zeroed
  ("MaskRobot") before it is returned or fed back.
* ``vf`` (Visual Foresight): RGB in, action tiled; nothing is masked.
* ``vf_state``: as ``vf`` with the current and future states tiled as well.

Per transition t -> t+1 (latent maps h x w = 6 x 8 for 48 x 64 images in both presets)::

    g_t, skips_t = encoder(input_t)                   # [N, g_dim, h, w]
    c_t          = tile(action_t, state_t, state_t+1) # [N, A + 2S, h, w]
    prior        = ConvLSTM_p([g_t, c_t])             -> N(mu_p, sigma_p), z: [N, z_dim, h, w]
    posterior    = ConvLSTM_q([g_target, c_t])        -> N(mu_q, sigma_q)   (training only)
    out_t        = ConvLSTM_f([g_t, c_t, z])          # [N, g_dim, h, w]
    rgb, alpha   = decoder(tanh(out_t), skips_t)
    frame_t+1    = alpha * rgb + (1 - alpha) * frame_t      (then MaskRobot for ``ra``)

With ``inpaint_hidden`` the ``ra`` kind composites over frame_t with its robot pixels filled from the
world around them (:func:`push_pull_inpaint`) rather than over black: a pixel the robot uncovers then
starts from its surroundings' colour, whatever the robot's shape, and the decoder only has to
correct it. The encoder still reads the frame with its robot pixels zeroed.

The posterior encodes the *target* frame t+1 (SVG's q(z_t | x_1..t)); the target's encoder input
uses its own mask in both mask slots, since the mask after it is not known at the last step.
Training samples z from the posterior; rollouts use the prior, its mean when deterministic.

Why one module: the spec, encoder, decoder, recurrent cells and the rollout share the shape
conventions above and change together; apart, each part would import all the others.
"""

from __future__ import annotations

from dataclasses import MISSING, asdict, dataclass, fields
from typing import Any, Literal, NamedTuple

import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import nn
from torch.nn import functional as F

from rac_core.images import grow_masks, push_pull_inpaint

__all__ = [
    "Kind",
    "KINDS",
    "Variant",
    "VARIANTS",
    "STATE_DIM",
    "PRESETS",
    "SVGSpec",
    "SVGOptions",
    "make_spec",
    "push_pull_inpaint",
    "SVG",
    "TrainOutput",
]

Kind = Literal["ra", "vf", "vf_state"]
KINDS: tuple[Kind, ...] = ("ra", "vf", "vf_state")
STATE_DIM = 5
"""Normalised end-effector state: x, y, z in [0, 1] by the workspace, yaw, gripper."""
MAX_MASK_MARGIN = 8
"""Largest ``mask_margin`` in pixels: wider would hide most of a 64 x 48 image behind an arm."""


@dataclass(frozen=True)
class Variant:
    """What a kind feeds the backbone.

    Attributes:
        robot_aware: masked RGB + current and future masks in, MaskRobot on every prediction.
        uses_state: current and future end-effector states tiled on the latent.
    """

    robot_aware: bool
    uses_state: bool


VARIANTS: dict[str, Variant] = {
    "ra": Variant(robot_aware=True, uses_state=True),
    "vf": Variant(robot_aware=False, uses_state=False),
    "vf_state": Variant(robot_aware=False, uses_state=True),
}

PRESETS: dict[str, dict[str, Any]] = {
    # Sizes of the paper (g_dim 256, z_dim 64, 256-wide ConvLSTMs, two-conv VGG blocks).
    "paper": dict(
        channels=(64, 128, 256, 256),
        convs_per_block=2,
        g_dim=256,
        z_dim=64,
        predictor_dim=256,
        predictor_layers=2,
        latent_dim=256,
        latent_layers=1,
        space_to_depth=False,
    ),
    # Lean enough to train on a 2-core CPU in minutes and to plan at interactive rates: no
    # convolution at full resolution (space-to-depth) and narrow ConvLSTMs.
    "cpu": dict(
        channels=(16, 32, 48),
        convs_per_block=1,
        g_dim=48,
        z_dim=8,
        predictor_dim=48,
        predictor_layers=1,
        latent_dim=24,
        latent_layers=1,
        space_to_depth=True,
    ),
}


@dataclass(frozen=True)
class SVGSpec:
    """Everything that fixes the network's shape; stored in every checkpoint.

    Attributes:
        image_size: (W, H) of the frames.
        action_dim: A.
        robot_aware: see :class:`Variant`.
        state_dim: S, 0 (no state) or 5.
        channels: encoder widths per level, finest first; each further level halves the resolution,
            so the latent is H / 2^(L-1) x W / 2^(L-1) (6 x 8 for 48 x 64 and 4 levels; one level
            fewer with ``space_to_depth``).
        convs_per_block: 3x3 conv + batch norm + leaky ReLU layers per VGG block.
        g_dim: channels of the spatial latent.
        z_dim: channels of the stochastic latent z.
        predictor_dim, predictor_layers: frame predictor ConvLSTM width and depth.
        latent_dim, latent_layers: prior and posterior ConvLSTM width and depth.
        space_to_depth: fold each 2x2 block of pixels into channels before the first level (and
            unfold after the last decoder level), so no convolution runs at full resolution; the
            latent is then H / 2^L x W / 2^L. Full-resolution convolutions with few channels are the
            slowest layers on a CPU; compositing over the previous frame keeps full-resolution detail.
        inpaint_hidden: robot-aware only: composite over the previous frame with its robot pixels
            filled from the visible world around them (:func:`push_pull_inpaint`) instead of over black,
            so that pixels the robot uncovers default to their surroundings whatever the robot's
            shape. False in checkpoints written before the option existed.
        mask_margin: robot-aware only: pixels within this many pixels of a robot mask count as
            robot (inputs, predictions and the world-pixel loss), since antialiasing blends the
            robot's colour into the pixels along its silhouette; 0 uses the masks as given.
    """

    image_size: tuple[int, int]
    action_dim: int
    robot_aware: bool
    state_dim: int
    channels: tuple[int, ...]
    convs_per_block: int
    g_dim: int
    z_dim: int
    predictor_dim: int
    predictor_layers: int
    latent_dim: int
    latent_layers: int
    space_to_depth: bool = False
    inpaint_hidden: bool = False
    mask_margin: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "image_size", tuple(int(v) for v in self.image_size))
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))
        if len(self.channels) < 2:
            raise ValueError(f"channels needs at least 2 levels, got {self.channels}")
        positive = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("robot_aware", "state_dim", "space_to_depth", "inpaint_hidden", "mask_margin")}
        for name, value in positive.items():
            values = value if isinstance(value, tuple) else (value,)
            if any(v < 1 for v in values):
                raise ValueError(f"SVG {name} must be positive, got {value}")
        if self.inpaint_hidden and not self.robot_aware:
            raise ValueError("inpaint_hidden needs a robot-aware spec: without masks no pixel is hidden")
        if not 0 <= self.mask_margin <= MAX_MASK_MARGIN or (self.mask_margin and not self.robot_aware):
            raise ValueError(f"mask_margin must be 0-{MAX_MASK_MARGIN} pixels and needs a robot-aware spec, got {self.mask_margin}")
        if self.state_dim not in (0, STATE_DIM):
            raise ValueError(f"state_dim must be 0 or {STATE_DIM}, got {self.state_dim}")
        factor = self.downsampling
        width, height = self.image_size
        if width % factor or height % factor:
            raise ValueError(
                f"image size {width}x{height} is not divisible by {factor}, which {len(self.channels)} "
                f"encoder levels need; use fewer channels levels or another image size"
            )

    @property
    def downsampling(self) -> int:
        """Image size / latent size."""
        return 2 ** (len(self.channels) - (0 if self.space_to_depth else 1))

    @property
    def subpixels(self) -> int:
        """k, image pixels per working-layout pixel: 4 with space-to-depth, else 1."""
        return 4 if self.space_to_depth else 1

    @property
    def in_channels(self) -> int:
        """Encoder input channels: RGB, plus current and future masks when robot-aware."""
        return 5 if self.robot_aware else 3

    @property
    def cond_dim(self) -> int:
        """Channels tiled on the latent: action, current state, future state."""
        return self.action_dim + 2 * self.state_dim

    @property
    def latent_size(self) -> tuple[int, int]:
        """(h, w) of the spatial latent."""
        return self.image_size[1] // self.downsampling, self.image_size[0] // self.downsampling

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists for tuples) for checkpoints."""
        out = asdict(self)
        out["image_size"] = list(self.image_size)
        out["channels"] = list(self.channels)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SVGSpec":
        names = {f.name for f in fields(cls)}
        optional = {f.name for f in fields(cls) if f.default is not MISSING}  # added after the first checkpoints
        unknown, missing = set(data) - names, names - set(data) - optional
        if unknown or missing:
            raise ValueError(f"SVG spec fields: unknown {sorted(unknown)}, missing {sorted(missing)}")
        return cls(**data)


class SVGOptions(BaseModel):
    """Backbone sizes as config fields: a preset plus optional overrides (None keeps the preset's).

    Attributes:
        preset: ``cpu`` (small, fast) or ``paper`` (the paper's sizes).
        channels, convs_per_block, g_dim, z_dim, predictor_dim, predictor_layers, latent_dim,
            latent_layers, space_to_depth: see :class:`SVGSpec`.
        inpaint_hidden, mask_margin: see :class:`SVGSpec`; they apply to the robot-aware kinds and
            are ignored by the others.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    preset: Literal["cpu", "paper"] = "cpu"
    channels: tuple[int, ...] | None = Field(None, min_length=2)
    convs_per_block: int | None = Field(None, ge=1)
    g_dim: int | None = Field(None, ge=1)
    z_dim: int | None = Field(None, ge=1)
    predictor_dim: int | None = Field(None, ge=1)
    predictor_layers: int | None = Field(None, ge=1)
    latent_dim: int | None = Field(None, ge=1)
    latent_layers: int | None = Field(None, ge=1)
    space_to_depth: bool | None = None
    inpaint_hidden: bool = False
    mask_margin: int = Field(0, ge=0, le=MAX_MASK_MARGIN)

    def sizes(self) -> dict[str, Any]:
        """The preset's sizes with the overrides applied."""
        sizes = dict(PRESETS[self.preset])
        for name in sizes:
            value = getattr(self, name)
            if value is not None:
                sizes[name] = tuple(value) if name == "channels" else value
        return sizes


def make_spec(kind: str, options: SVGOptions, image_size: tuple[int, int], action_dim: int) -> SVGSpec:
    """The spec of a ``kind`` network for ``image_size`` (W, H) and ``action_dim`` with ``options``' sizes."""
    if kind not in VARIANTS:
        raise ValueError(f"unknown learned world model kind {kind!r}; expected one of {', '.join(VARIANTS)}")
    variant = VARIANTS[kind]
    return SVGSpec(
        image_size=image_size,
        action_dim=action_dim,
        robot_aware=variant.robot_aware,
        state_dim=STATE_DIM if variant.uses_state else 0,
        inpaint_hidden=options.inpaint_hidden and variant.robot_aware,
        mask_margin=options.mask_margin if variant.robot_aware else 0,
        **options.sizes(),
    )


def _vgg_block(cin: int, cout: int, convs: int, stride: int = 1) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(convs):
        layers += [
            nn.Conv2d(cin if i == 0 else cout, cout, 3, stride if i == 0 else 1, 1, bias=False),
            nn.BatchNorm2d(cout),
            nn.LeakyReLU(0.2, inplace=True),
        ]
    return nn.Sequential(*layers)


class Encoder(nn.Module):
    """VGG-style encoder: working-layout input [N, C_in * k, H', W'] -> latent [N, g_dim, h, w] (tanh), one skip per level."""

    def __init__(self, spec: SVGSpec) -> None:
        super().__init__()
        widths = spec.channels
        first = spec.in_channels * spec.subpixels
        self.levels = nn.ModuleList(
            _vgg_block(first if i == 0 else widths[i - 1], widths[i], spec.convs_per_block, 1 if i == 0 else 2)
            for i in range(len(widths))
        )
        self.head = nn.Sequential(nn.Conv2d(widths[-1], spec.g_dim, 3, 1, 1, bias=False), nn.BatchNorm2d(spec.g_dim), nn.Tanh())

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        skips = []
        for level in self.levels:
            x = level(x)
            skips.append(x)
        return self.head(x), skips


def _upsample2(x: torch.Tensor) -> torch.Tensor:
    """Nearest-neighbour x2 upsampling of [N, C, h, w] (one copy; twice as fast as F.interpolate on CPU)."""
    n, c, h, w = x.shape
    return x[:, :, :, None, :, None].expand(n, c, h, 2, w, 2).reshape(n, c, 2 * h, 2 * w)


class Decoder(nn.Module):
    """Mirror of the encoder with skip connections: latent [N, g_dim, h, w] -> working-layout logits [N, 4k, H', W'] (RGB, alpha)."""

    def __init__(self, spec: SVGSpec) -> None:
        super().__init__()
        widths = spec.channels
        deepest = len(widths) - 1
        self.levels = nn.ModuleList()
        for i in range(deepest, 0, -1):
            cin = (spec.g_dim if i == deepest else widths[i]) + widths[i]
            self.levels.append(_vgg_block(cin, widths[i - 1], spec.convs_per_block))
        # The first level is the costliest: one block fewer there, then straight to the output.
        self.top = _vgg_block(2 * widths[0], widths[0], spec.convs_per_block - 1) if spec.convs_per_block > 1 else nn.Identity()
        self.out = nn.Conv2d(widths[0] if spec.convs_per_block > 1 else 2 * widths[0], 4 * spec.subpixels, 3, 1, 1)

    def forward(self, h: torch.Tensor, skips: list[torch.Tensor]) -> torch.Tensor:
        for level, skip in zip(self.levels, reversed(skips[1:])):
            h = _upsample2(level(torch.cat([h, skip], 1)))
        return self.out(self.top(torch.cat([h, skips[0]], 1)))


class ConvLSTMCell(nn.Module):
    """One ConvLSTM layer; all four gates from one 3x3 convolution of [input, hidden]."""

    def __init__(self, cin: int, hidden: int) -> None:
        super().__init__()
        self.hidden = hidden
        self.gates = nn.Conv2d(cin + hidden, 4 * hidden, 3, 1, 1)
        with torch.no_grad():  # forget-gate bias 1: remember by default early in training
            self.gates.bias.zero_()
            self.gates.bias[hidden : 2 * hidden] = 1.0

    def forward(
        self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        if state is None:
            zeros = x.new_zeros(x.shape[0], self.hidden, *x.shape[2:])
            state = (zeros, zeros)
        h, c = state
        i, f, o, g = self.gates(torch.cat([x, h], 1)).chunk(4, 1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, (h, c)


LSTMState = list[tuple[torch.Tensor, torch.Tensor]] | None


class ConvLSTM(nn.Module):
    """1x1 embedding, ``layers`` ConvLSTM cells, 3x3 output convolution."""

    def __init__(self, cin: int, hidden: int, layers: int, cout: int) -> None:
        super().__init__()
        self.embed = nn.Conv2d(cin, hidden, 1)
        self.cells = nn.ModuleList(ConvLSTMCell(hidden, hidden) for _ in range(layers))
        self.out = nn.Conv2d(hidden, cout, 3, 1, 1)

    def forward(self, x: torch.Tensor, state: LSTMState) -> tuple[torch.Tensor, LSTMState]:
        h = self.embed(x)
        new_state = []
        for i, cell in enumerate(self.cells):
            h, s = cell(h, None if state is None else state[i])
            new_state.append(s)
        return self.out(h), new_state


class TrainOutput(NamedTuple):
    """What a training forward pass returns.

    Attributes:
        predictions: [N, T, 3, H, W] predicted frames 1..T (robot pixels zeroed for robot-aware models).
        kl: [N, T] KL(posterior || prior) of each transition, summed over z's dimensions.
    """

    predictions: torch.Tensor
    kl: torch.Tensor


def _gaussian_kl(mu_q: torch.Tensor, logvar_q: torch.Tensor, mu_p: torch.Tensor, logvar_p: torch.Tensor) -> torch.Tensor:
    kl = 0.5 * (logvar_p - logvar_q + (logvar_q.exp() + (mu_q - mu_p) ** 2) / logvar_p.exp() - 1.0)
    return kl.flatten(1).sum(1)


class SVG(nn.Module):
    """Action-conditioned SVG with a learned prior; see the module docstring for one transition.

    ``forward`` is the training pass (so DistributedDataParallel can wrap it); ``rollout`` is the
    planning pass. Inside, frames and masks live in the *working layout*: with space-to-depth each
    2x2 pixel block is folded into channels once on the way in and unfolded once on the way out,
    and the compositing and masking of every step happen in that layout.
    """

    def __init__(self, spec: SVGSpec) -> None:
        super().__init__()
        self.spec = spec
        self.encoder = Encoder(spec)
        self.decoder = Decoder(spec)
        g, c, z = spec.g_dim, spec.cond_dim, spec.z_dim
        self.predictor = ConvLSTM(g + c + z, spec.predictor_dim, spec.predictor_layers, g)
        self.prior = ConvLSTM(g + c, spec.latent_dim, spec.latent_layers, 2 * z)
        self.posterior = ConvLSTM(g + c, spec.latent_dim, spec.latent_layers, 2 * z)

    # -- layout -----------------------------------------------------------------------------------

    def _fold(self, x: torch.Tensor) -> torch.Tensor:
        """[..., C, H, W] -> working layout [..., C * k, H', W']."""
        if not self.spec.space_to_depth:
            return x
        return F.pixel_unshuffle(x.flatten(0, -4), 2).unflatten(0, x.shape[:-3])

    def _unfold(self, x: torch.Tensor) -> torch.Tensor:
        """Working layout [..., C * k, H', W'] -> [..., C, H, W]."""
        if not self.spec.space_to_depth:
            return x
        return F.pixel_shuffle(x.flatten(0, -4), 2).unflatten(0, x.shape[:-3])

    def robot_masks(self, masks: torch.Tensor) -> torch.Tensor:
        """The masks this network treats as robot: bool [..., H, W] grown by ``spec.mask_margin`` pixels."""
        return grow_masks(masks, self.spec.mask_margin)

    def _fold_masks(self, masks: torch.Tensor, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
        """Bool masks [N, F, H, W] -> (mask, keep = 1 - mask), each [N, F, k, H', W'] float."""
        mask = self._fold(masks.unsqueeze(-3).to(dtype))
        return mask, 1.0 - mask

    def _mask_robot(self, frames: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        """MaskRobot in the working layout: frames [..., 3k, H', W'] times keep [..., k, H', W']."""
        k = self.spec.subpixels
        return (frames.unflatten(-3, (3, k)) * keep.unsqueeze(-4)).flatten(-4, -3)

    # -- pieces of one transition -------------------------------------------------------------

    def _encoder_input(self, frame: torch.Tensor, mask: torch.Tensor | None, next_mask: torch.Tensor | None) -> torch.Tensor:
        """[N, C_in * k, H', W']: the (masked) frame, then the current and future masks when robot-aware."""
        if not self.spec.robot_aware:
            return frame
        return torch.cat([frame, mask, next_mask], 1)

    def _condition(self, actions: torch.Tensor, states: torch.Tensor | None, t: int) -> torch.Tensor:
        """Action t and states t, t+1 tiled on the latent: [N, cond_dim, h, w]."""
        parts = [actions[:, t]]
        if self.spec.state_dim:
            parts += [states[:, t], states[:, t + 1]]
        v = torch.cat(parts, 1)
        return v[:, :, None, None].expand(-1, -1, *self.spec.latent_size)

    def _inpaint(self, frame: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        """:func:`push_pull_inpaint` in the working layout: frame [N, 3k, H', W'], keep [N, k, H', W']."""
        if not self.spec.space_to_depth:
            return push_pull_inpaint(frame, keep)
        image = F.pixel_shuffle(frame, 2)
        return F.pixel_unshuffle(push_pull_inpaint(image, F.pixel_shuffle(keep, 2)), 2)

    def _decode(
        self, h: torch.Tensor, skips: list[torch.Tensor], frame: torch.Tensor, keep_now: torch.Tensor | None, keep_next: torch.Tensor | None
    ) -> torch.Tensor:
        """Composite the decoder's RGB over ``frame`` with its alpha; zero future robot pixels.

        ``keep_now`` / ``keep_next`` = 1 - the robot mask of ``frame`` / of the predicted frame
        (None for the kinds without masks); with ``inpaint_hidden`` the frame's robot pixels are filled
        before compositing.
        """
        k = self.spec.subpixels
        logits = self.decoder(torch.tanh(h), skips)
        rgb = torch.sigmoid(logits[:, : 3 * k]).unflatten(1, (3, k))
        alpha = torch.sigmoid(logits[:, 3 * k :]).unsqueeze(1)
        base = self._inpaint(frame, keep_now) if self.spec.inpaint_hidden else frame
        out = alpha * rgb + (1.0 - alpha) * base.unflatten(1, (3, k))
        if keep_next is not None:
            out = out * keep_next.unsqueeze(1)
        return out.flatten(1, 2)

    def _check(self, actions: torch.Tensor, masks: torch.Tensor | None, states: torch.Tensor | None) -> None:
        spec = self.spec
        if actions.ndim != 3 or actions.shape[-1] != spec.action_dim:
            raise ValueError(f"actions must be [N, T, {spec.action_dim}], got {tuple(actions.shape)}")
        n, steps = actions.shape[:2]
        width, height = spec.image_size
        if spec.robot_aware and (masks is None or tuple(masks.shape) != (n, steps + 1, height, width)):
            got = None if masks is None else tuple(masks.shape)
            raise ValueError(f"robot-aware model needs masks [N, T+1, H, W] = {[n, steps + 1, height, width]}, got {got}")
        if spec.state_dim and (states is None or tuple(states.shape) != (n, steps + 1, spec.state_dim)):
            got = None if states is None else tuple(states.shape)
            raise ValueError(f"this model needs states [N, T+1, {spec.state_dim}] = {[n, steps + 1, spec.state_dim]}, got {got}")

    # -- training ---------------------------------------------------------------------------------

    def forward(
        self,
        images: torch.Tensor,
        actions: torch.Tensor,
        masks: torch.Tensor | None = None,
        states: torch.Tensor | None = None,
        teacher: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> TrainOutput:
        """Training pass over a subsequence, z from the posterior.

        Args:
            images: [N, T+1, 3, H, W] float in [0, 1], frames 0..T.
            actions: [N, T, A]; action t takes frame t to t+1.
            masks: [N, T+1, H, W] bool robot masks (robot-aware models; grown by ``mask_margin``).
            states: [N, T+1, S] normalised end-effector states (models with state).
            teacher: [N, T] bool; where True the input of step t is ground-truth frame t, else the
                model's own prediction (scheduled sampling). Column 0 is ignored (always ground
                truth); None means always ground truth.
            generator: source of the posterior noise.
        """
        self._check(actions, masks, states)
        n, steps = actions.shape[:2]
        width, height = self.spec.image_size
        if tuple(images.shape) != (n, steps + 1, 3, height, width):
            raise ValueError(f"images must be [N, T+1, 3, H, W] = {[n, steps + 1, 3, height, width]}, got {tuple(images.shape)}")
        frames = self._fold(images)
        mask = keep = None
        if self.spec.robot_aware:
            mask, keep = self._fold_masks(self.robot_masks(masks), images.dtype)
            frames = self._mask_robot(frames, keep)
        # The targets are known in advance: encode all of them in one batch for the posterior.
        targets = frames[:, 1:].flatten(0, 1)
        target_masks = None if mask is None else mask[:, 1:].flatten(0, 1)
        g_targets = self.encoder(self._encoder_input(targets, target_masks, target_masks))[0].unflatten(0, (n, steps))

        predictions, kls = [], []
        frame = frames[:, 0]
        s_pred = s_prior = s_post = None
        for t in range(steps):
            if t > 0:
                truth = frames[:, t]
                frame = truth if teacher is None else torch.where(teacher[:, t, None, None, None], truth, frame)
            g, skips = self.encoder(self._encoder_input(frame, *self._mask_pair(mask, t)))
            cond = self._condition(actions, states, t)
            q, s_post = self.posterior(torch.cat([g_targets[:, t], cond], 1), s_post)
            p, s_prior = self.prior(torch.cat([g, cond], 1), s_prior)
            mu_q, logvar_q = q.chunk(2, 1)
            mu_p, logvar_p = p.chunk(2, 1)
            noise = torch.randn(mu_q.shape, generator=generator, device=mu_q.device, dtype=mu_q.dtype)
            z = mu_q + (0.5 * logvar_q).exp() * noise
            h, s_pred = self.predictor(torch.cat([g, cond, z], 1), s_pred)
            frame = self._decode(h, skips, frame, *self._keep_pair(keep, t))
            predictions.append(frame)
            kls.append(_gaussian_kl(mu_q, logvar_q, mu_p, logvar_p))
        return TrainOutput(self._unfold(torch.stack(predictions, 1)), torch.stack(kls, 1))

    @staticmethod
    def _keep_pair(keep: torch.Tensor | None, t: int) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        return (None, None) if keep is None else (keep[:, t], keep[:, t + 1])

    @staticmethod
    def _mask_pair(mask: torch.Tensor | None, t: int) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        return (None, None) if mask is None else (mask[:, t], mask[:, t + 1])

    # -- planning ---------------------------------------------------------------------------------

    def rollout(
        self,
        start: torch.Tensor,
        actions: torch.Tensor,
        masks: torch.Tensor | None = None,
        states: torch.Tensor | None = None,
        sample: bool = False,
        generator: torch.Generator | None = None,
        memory: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Predict T frames from one start frame per row (the paper's Test algorithm), z from the prior.

        Batched over N; the only loop is over T. Call under ``torch.inference_mode()`` in eval mode
        for planning.

        Args:
            start: [N, 3, H, W] or [1, 3, H, W] (broadcast) float in [0, 1].
            actions: [N, T, A].
            masks: [N, T+1, H, W] bool: the start frame's robot mask, then the T future masks
                (grown by ``mask_margin`` here).
            states: [N, T+1, S]: the start state, then the T future states.
            sample: draw z from the prior; False uses the prior mean (deterministic).
            generator: source of the prior noise when sampling.
            memory: robot-aware models only: (colours [N or 1, 3, H, W], known [N or 1, H, W] bool),
                the world last seen at each pixel (:class:`rac_core.world_memory.WorldMemory`).
                A pixel that is robot in one step's input and world in its prediction takes the
                remembered colour where one is known, instead of the decoder's guess.

        Returns:
            [N, T, 3, H, W] predicted frames; robot-aware models zero each frame's future robot pixels
            (those of :meth:`robot_masks`).
        """
        self._check(actions, masks, states)
        n, steps = actions.shape[:2]
        frame = self._fold(start).expand(n, -1, -1, -1)
        mask = keep = None
        if self.spec.robot_aware:
            mask, keep = self._fold_masks(self.robot_masks(masks), start.dtype)
            frame = self._mask_robot(frame, keep[:, 0])
        remembered = self._fold_memory(memory, start.dtype)
        predictions = []
        s_pred = s_prior = None
        for t in range(steps):
            g, skips = self.encoder(self._encoder_input(frame, *self._mask_pair(mask, t)))
            cond = self._condition(actions, states, t)
            p, s_prior = self.prior(torch.cat([g, cond], 1), s_prior)
            mu_p, logvar_p = p.chunk(2, 1)
            if sample:
                noise = torch.randn(mu_p.shape, generator=generator, device=mu_p.device, dtype=mu_p.dtype)
                z = mu_p + (0.5 * logvar_p).exp() * noise
            else:
                z = mu_p
            h, s_pred = self.predictor(torch.cat([g, cond, z], 1), s_pred)
            frame = self._decode(h, skips, frame, *self._keep_pair(keep, t))
            if remembered is not None:
                colours, known = remembered
                uncovered = (mask[:, t] * keep[:, t + 1] * known).unsqueeze(1)  # [N, 1, k, H', W']
                frame = torch.lerp(frame.unflatten(1, (3, -1)), colours, uncovered).flatten(1, 2)
            predictions.append(frame)
        return self._unfold(torch.stack(predictions, 1))

    def _fold_memory(self, memory: tuple[torch.Tensor, torch.Tensor] | None, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor] | None:
        """(colours [N, 3, H, W], known [N, H, W]) -> working layout ([N, 3, k, H', W'], [N, k, H', W']) float."""
        if memory is None:
            return None
        if not self.spec.robot_aware:
            raise ValueError("a world memory needs a robot-aware model: only it knows which pixels the robot uncovers")
        colours, known = memory
        width, height = self.spec.image_size
        if colours.ndim != 4 or tuple(colours.shape[1:]) != (3, height, width) or tuple(known.shape) != (colours.shape[0], height, width):
            raise ValueError(f"memory must be colours [N, 3, {height}, {width}] and known [N, {height}, {width}], got {tuple(colours.shape)} and {tuple(known.shape)}")
        return self._fold(colours.to(dtype)).unflatten(1, (3, -1)), self._fold(known[:, None].to(dtype))
