"""A learned world model of any pixel env: p(next frame | last k frames, action), with a reward and a
termination head, trained from the real replay (issue 45).

Two kinds of frame model, one interface (:class:`WorldModel`):

* ``conv`` (the default, :class:`ConvFrameModel`): a small deterministic encoder-decoder with skip
  connections, as SimPLe's deterministic video model is (Kaiser et al. 2020), far smaller. The k
  context frames enter as channels; the action enters as a learned per-channel bias at the bottleneck
  and at each decoder level. It predicts the change from the newest frame (its output layer starts at
  zero: a fresh model predicts "nothing moves", the strongest cheap baseline), trained by MSE.
* ``diffusion`` (:class:`DiffusionFrameModel`): DIAMOND's idea (Alonso et al. 2024): a denoiser of the
  next frame conditioned on the past frames by channel concatenation and on the action by an embedding
  (``diffusers.UNet2DModel``'s class embedding, added to the timestep embedding). DDPM training on a
  cosine schedule with x0-prediction, sampled by DDIM in ``diffusion_steps`` steps (DIAMOND samples
  its EDM model in 3 steps). Slower than ``conv`` by the number of steps at sampling time.

The frame loss may weight the pixels that change between the newest context frame and the real next
frame (``moving_weight``: each such pixel counts ``1 + moving_weight`` times): in a world whose moving
object is a few pixels (navigation's agent, CartPole's pole) the unweighted MSE is nearly all pixels
that copying already gets right, and the model learns to blur the object away.

The heads (:class:`OutcomeHeads`) read the context, the action and the next frame (``heads_on``: the
real next frame in training, or the frame model's own prediction, as they read in dreams) and give the reward (MSE on the reward divided by the real
rewards' spread, fixed at the first fit) and the termination logit (BCE, terminal rows weighted by the
non-terminal to terminal ratio of the batch, capped at 20: terminations are rare).

Frames are uint8 (C, H, W) everywhere outside the networks; the networks see floats in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

Kind = Literal["conv", "diffusion"]
MAX_POS_WEIGHT = 20.0  # cap on the termination loss's weight of terminal rows


class ModelBatch(NamedTuple):
    """Real transitions for the world model: ``context`` uint8 [B, k, C, H, W] (oldest first, the
    newest is the frame the action was taken on), ``actions`` [B], ``rewards`` [B] (one step, as the
    env gave it), ``terminated`` [B] bool, ``next_frame`` uint8 [B, C, H, W]."""

    context: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    next_frame: np.ndarray


@dataclass(frozen=True)
class ModelShape:
    """What a world model is built for: one frame's (C, H, W), k context frames, the action count."""

    channels: int
    height: int
    width: int
    context: int
    n_actions: int


@dataclass(frozen=True)
class ModelSettings:
    kind: Kind = "conv"
    width: int = 32                 # channels of the first level (the second and the bottleneck have 2x)
    learning_rate: float = 3e-4
    diffusion_steps: int = 3        # DDIM steps per sampled frame (diffusion only)
    train_timesteps: int = 1000     # DDPM noise levels in training (diffusion only; Ho et al. 2020)
    moving_weight: float = 0.0      # extra weight of the pixels that change in the frame loss (0: plain MSE)
    heads_on: Literal["real", "predicted"] = "real"   # the next frame the heads are trained on


def to_unit(frames: torch.Tensor) -> torch.Tensor:
    return frames.float() / 255.0


def to_uint8(x: torch.Tensor) -> np.ndarray:
    return (x.clamp(0.0, 1.0) * 255.0).round().to(torch.uint8).cpu().numpy()


def flat_context(context: torch.Tensor) -> torch.Tensor:
    """[B, k, C, H, W] uint8 -> [B, k*C, H, W] floats in [0, 1]."""
    b, k, c, h, w = context.shape
    return to_unit(context).reshape(b, k * c, h, w)


def moving_mask(last: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """1.0 where the next frame differs from the newest context frame (by more than rounding), else 0.0."""
    return ((target - last).abs() > 0.5 / 255.0).float()


def frame_mse(pred: torch.Tensor, target: torch.Tensor, last: torch.Tensor, moving_weight: float = 0.0) -> torch.Tensor:
    """MSE with each pixel that changes between ``last`` and ``target`` weighted ``1 + moving_weight``
    (the weights normalised to mean 1 per batch, so the loss stays on the plain MSE's scale). Pure."""
    if moving_weight == 0.0:
        return F.mse_loss(pred, target)
    w = 1.0 + moving_weight * moving_mask(last, target)
    return (w * (pred - target) ** 2).sum() / w.sum()


def termination_loss(logits: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
    """BCE with terminal rows weighted by (non-terminal / terminal) of the batch, at most 20."""
    pos = terminated.sum()
    weight = ((terminated.numel() - pos) / pos.clamp(min=1.0)).clamp(1.0, MAX_POS_WEIGHT)
    return F.binary_cross_entropy_with_logits(logits, terminated, pos_weight=weight)


class ConvFrameModel(nn.Module):
    """Context frames + action -> the next frame (deterministic), an encoder-decoder with skips."""

    def __init__(self, shape: ModelShape, width: int = 32):
        super().__init__()
        c_in, w2 = shape.channels * shape.context, 2 * width
        self.enc1 = nn.Conv2d(c_in, width, 3, padding=1)
        self.enc2 = nn.Conv2d(width, w2, 3, stride=2, padding=1)
        self.enc3 = nn.Conv2d(w2, w2, 3, stride=2, padding=1)
        self.mid = nn.Conv2d(w2, w2, 3, padding=1)
        self.dec2 = nn.Conv2d(2 * w2, w2, 3, padding=1)
        self.dec1 = nn.Conv2d(w2 + width, width, 3, padding=1)
        self.out = nn.Conv2d(width, shape.channels, 3, padding=1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)
        # the action as a bias per channel at the bottleneck and at each decoder level
        self.act_mid = nn.Embedding(shape.n_actions, w2)
        self.act_dec2 = nn.Embedding(shape.n_actions, w2)
        self.act_dec1 = nn.Embedding(shape.n_actions, width)

    def forward(self, context: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """uint8 context [B, k, C, H, W], actions [B] -> next frame in [0, 1] (not clamped)."""
        x = flat_context(context)
        last = to_unit(context[:, -1])
        h1 = F.relu(self.enc1(x))
        h2 = F.relu(self.enc2(h1))
        z = F.relu(self.enc3(h2)) + self.act_mid(actions)[:, :, None, None]
        z = F.relu(self.mid(z))
        z = F.interpolate(z, size=h2.shape[-2:], mode="nearest")
        z = F.relu(self.dec2(torch.cat([z, h2], 1)) + self.act_dec2(actions)[:, :, None, None])
        z = F.interpolate(z, size=h1.shape[-2:], mode="nearest")
        z = F.relu(self.dec1(torch.cat([z, h1], 1)) + self.act_dec1(actions)[:, :, None, None])
        return last + self.out(z)

    def loss(self, context: torch.Tensor, actions: torch.Tensor, target: torch.Tensor,
             gen: torch.Generator | None = None, moving_weight: float = 0.0) -> torch.Tensor:
        return frame_mse(self(context, actions), target, to_unit(context[:, -1]), moving_weight)

    @torch.no_grad()
    def predict(self, context: torch.Tensor, actions: torch.Tensor, gen: torch.Generator | None = None) -> torch.Tensor:
        return self(context, actions).clamp(0.0, 1.0)


def _padded(h: int, w: int, levels: int) -> tuple[int, int]:
    m = 2 ** (levels - 1)
    return -(-h // m) * m, -(-w // m) * m


class DiffusionFrameModel(nn.Module):
    """DIAMOND-style: a UNet denoises the next frame given the past frames (channel concat) and the
    action (class embedding); x0-prediction, DDPM noise in training, DDIM steps in sampling."""

    def __init__(self, shape: ModelShape, width: int = 32, steps: int = 3, train_timesteps: int = 1000):
        super().__init__()
        from diffusers import DDIMScheduler, DDPMScheduler, UNet2DModel  # diffusers imports slowly: only here

        self.shape, self.steps = shape, steps
        self.size = _padded(shape.height, shape.width, 2)
        c = shape.channels
        self.unet = UNet2DModel(sample_size=self.size, in_channels=c * (shape.context + 1), out_channels=c,
                                block_out_channels=(width, 2 * width), layers_per_block=1,
                                down_block_types=("DownBlock2D", "DownBlock2D"), up_block_types=("UpBlock2D", "UpBlock2D"),
                                norm_num_groups=8, num_class_embeds=shape.n_actions)
        kw = dict(num_train_timesteps=train_timesteps, beta_schedule="squaredcos_cap_v2", prediction_type="sample")
        self.noise = DDPMScheduler(**kw)
        self.sampler = DDIMScheduler(**kw, timestep_spacing="trailing", clip_sample=True)

    def _pad(self, x: torch.Tensor) -> torch.Tensor:
        return F.pad(x, (0, self.size[1] - x.shape[-1], 0, self.size[0] - x.shape[-2]))

    def _denoise(self, noisy: torch.Tensor, ctx: torch.Tensor, t: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        out = self.unet(self._pad(torch.cat([noisy, ctx], 1)), t, class_labels=actions).sample
        return out[..., : noisy.shape[-2], : noisy.shape[-1]]

    def loss(self, context: torch.Tensor, actions: torch.Tensor, target: torch.Tensor,
             gen: torch.Generator | None = None, moving_weight: float = 0.0) -> torch.Tensor:
        x0, ctx = target * 2 - 1, flat_context(context) * 2 - 1
        t = torch.randint(0, self.noise.config.num_train_timesteps, (len(x0),), generator=gen).to(x0.device)
        eps = torch.randn(x0.shape, generator=gen).to(x0.device)
        last = to_unit(context[:, -1]) * 2 - 1
        return frame_mse(self._denoise(self.noise.add_noise(x0, eps, t), ctx, t, actions), x0, last, moving_weight)

    @torch.no_grad()
    def predict(self, context: torch.Tensor, actions: torch.Tensor, gen: torch.Generator | None = None) -> torch.Tensor:
        ctx = flat_context(context) * 2 - 1
        c, h, w = self.shape.channels, self.shape.height, self.shape.width
        x = torch.randn((len(ctx), c, h, w), generator=gen).to(ctx.device)
        self.sampler.set_timesteps(self.steps)
        for t in self.sampler.timesteps:
            x0 = self._denoise(x, ctx, t.expand(len(x)).to(ctx.device), actions)
            x = self.sampler.step(x0, t, x, eta=0.0).prev_sample
        return ((x + 1) / 2).clamp(0.0, 1.0)


class OutcomeHeads(nn.Module):
    """Context + action + next frame -> (reward / reward_spread, termination logit)."""

    def __init__(self, shape: ModelShape, width: int = 32):
        super().__init__()
        c_in = shape.channels * (shape.context + 1)
        self.conv = nn.Sequential(nn.Conv2d(c_in, width, 3, stride=2, padding=1), nn.ReLU(),
                                  nn.Conv2d(width, 2 * width, 3, stride=2, padding=1), nn.ReLU(),
                                  nn.AdaptiveAvgPool2d(4), nn.Flatten())
        self.act = nn.Embedding(shape.n_actions, 32)
        self.mlp = nn.Sequential(nn.Linear(2 * width * 16 + 32, 128), nn.ReLU(), nn.Linear(128, 2))

    def forward(self, context: torch.Tensor, actions: torch.Tensor, next_frame: torch.Tensor) -> torch.Tensor:
        """``next_frame`` floats in [0, 1] -> [B, 2]: scaled reward, termination logit."""
        h = self.conv(torch.cat([flat_context(context), next_frame], 1))
        return self.mlp(torch.cat([h, self.act(actions)], 1))


class Prediction(NamedTuple):
    next_frame: np.ndarray     # uint8 [B, C, H, W]
    rewards: np.ndarray        # float32 [B]
    terminated: np.ndarray     # bool [B]: predicted probability > 0.5


class WorldModel:
    """A frame model of ``settings.kind`` plus the outcome heads, one Adam optimizer over both."""

    def __init__(self, shape: ModelShape, settings: ModelSettings, device: str | torch.device = "cpu", seed: int = 0):
        torch.manual_seed(seed)
        self.shape, self.settings, self.device = shape, settings, torch.device(device)
        if settings.kind == "conv":
            self.frames: nn.Module = ConvFrameModel(shape, settings.width)
        else:
            self.frames = DiffusionFrameModel(shape, settings.width, settings.diffusion_steps, settings.train_timesteps)
        self.heads = OutcomeHeads(shape, settings.width)
        self.frames.to(self.device)
        self.heads.to(self.device)
        self.optimizer = torch.optim.Adam([*self.frames.parameters(), *self.heads.parameters()],
                                          lr=settings.learning_rate)
        self.reward_spread = 1.0   # set from the real rewards at the first fit
        self.gen = torch.Generator().manual_seed(seed)
        self.fit_steps = 0

    def _tensors(self, batch: ModelBatch) -> tuple[torch.Tensor, ...]:
        d = self.device
        return (torch.as_tensor(batch.context, device=d), torch.as_tensor(batch.actions, dtype=torch.long, device=d),
                torch.as_tensor(batch.rewards, dtype=torch.float32, device=d),
                torch.as_tensor(batch.terminated, dtype=torch.float32, device=d),
                to_unit(torch.as_tensor(batch.next_frame, device=d)))

    def train_step(self, batch: ModelBatch) -> dict[str, float]:
        """One Adam step on frame + reward + termination losses; the three losses."""
        ctx, act, rew, term, nxt = self._tensors(batch)
        frame_loss = self.frames.loss(ctx, act, nxt, self.gen, self.settings.moving_weight)
        seen = nxt
        if self.settings.heads_on == "predicted":   # the frame the heads will read in dreams, rounded as there
            with torch.no_grad():
                seen = torch.round(self.frames.predict(ctx, act, self.gen) * 255.0) / 255.0
        out = self.heads(ctx, act, seen)
        reward_loss = F.mse_loss(out[:, 0], rew / self.reward_spread)
        term_loss = termination_loss(out[:, 1], term)
        self.optimizer.zero_grad(set_to_none=True)
        (frame_loss + reward_loss + term_loss).backward()
        self.optimizer.step()
        self.fit_steps += 1
        return {"frame": frame_loss.item(), "reward": reward_loss.item(), "termination": term_loss.item()}

    @torch.no_grad()
    def predict(self, context: np.ndarray, actions: np.ndarray) -> Prediction:
        """The next frame, reward and termination for uint8 ``context`` [B, k, C, H, W] and ``actions``."""
        self.frames.eval()
        self.heads.eval()
        ctx = torch.as_tensor(context, device=self.device)
        act = torch.as_tensor(np.asarray(actions), dtype=torch.long, device=self.device)
        nxt = self.frames.predict(ctx, act, self.gen)
        # the heads see the frame as the agent will: rounded to uint8
        nxt = torch.round(nxt * 255.0) / 255.0
        out = self.heads(ctx, act, nxt)
        self.frames.train()
        self.heads.train()
        return Prediction(to_uint8(nxt), (out[:, 0] * self.reward_spread).cpu().numpy().astype(np.float32),
                          (out[:, 1] > 0).cpu().numpy())

    def state_dict(self) -> dict:
        return {"frames": self.frames.state_dict(), "heads": self.heads.state_dict(),
                "optimizer": self.optimizer.state_dict(), "reward_spread": self.reward_spread,
                "fit_steps": self.fit_steps, "gen": self.gen.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.frames.load_state_dict(state["frames"])
        self.heads.load_state_dict(state["heads"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.reward_spread = float(state["reward_spread"])
        self.fit_steps = int(state["fit_steps"])
        self.gen.set_state(state["gen"])


__all__ = ["ConvFrameModel", "DiffusionFrameModel", "Kind", "ModelBatch", "ModelSettings", "ModelShape",
           "OutcomeHeads", "Prediction", "WorldModel", "frame_mse", "moving_mask", "termination_loss"]
