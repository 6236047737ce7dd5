"""White-box FGSM/PGD on a Q-network, and black-box transfer from a surrogate.

The loss is the cross-entropy between softmax(Q) and an action label (Huang et al. 2017,
"Adversarial attacks on neural network policies"): untargeted attacks *ascend* it for the greedy
action (pushing the agent away from what it would do), targeted attacks *descend* it for the chosen
action. FGSM is one signed step of size eps (Goodfellow et al. 2015); PGD takes ``steps`` signed steps
of ``alpha`` (default 2.5*eps/steps, Madry et al. 2018) from a random start in the eps-ball,
projecting back onto the ball and the valid range after each.

Scaling. pixelpilot Q-networks take uint8 images and divide by 255 themselves (``ImageInput``); a
*float* image is passed through unchanged, so it must already be in [0, 1]. Gradients are therefore
taken w.r.t. ``x/255`` (images) or the raw float vector. ``eps`` is a fraction of the input's range:
for uint8 images that is ``floor(eps*255)`` whole grey levels (4/255 -> 4), and the result is
rounded back to uint8: since the clean image and the budget are whole grey levels, the rounded image
stays inside the eps-ball and inside [0, 255]. Float Box vectors use ``eps*(high - low)`` (or
``eps`` in the vector's own units where the bounds are infinite) and are clipped into the space.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.envs.make import make_env
from pixelpilot.evaluation.evaluate import load_policy


def _is_image(space: gym.spaces.Box) -> bool:
    return space.dtype == np.uint8


def _levels(eps: float) -> int:
    """Whole grey levels in a budget given as a fraction of 255 (1e-6 absorbs 4/255*255 = 3.9999...)."""
    return int(np.floor(eps * 255 + 1e-6))


@dataclass
class _Input:
    """One attacked key in network units: x0 (clean), the eps-box bounds within the valid range,
    and ``scale``: one unit of eps/alpha in network units (1 for images in [0, 1], the range for
    float vectors)."""

    key: str | None
    x0: torch.Tensor
    lo: torch.Tensor
    hi: torch.Tensor
    scale: torch.Tensor | float
    image: bool
    dtype: np.dtype


def _prepare(obs: np.ndarray, space: gym.spaces.Box, eps: float, device: torch.device, key) -> _Input:
    if _is_image(space):
        x0 = torch.as_tensor(np.ascontiguousarray(obs), device=device).float() / 255.0
        e = _levels(eps) / 255.0
        lo, hi = (x0 - e).clamp_(min=0.0), (x0 + e).clamp_(max=1.0)
        return _Input(key, x0, lo, hi, 1.0, True, np.dtype(np.uint8))
    x0 = torch.as_tensor(np.ascontiguousarray(obs), device=device).float()
    low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    # bounds at float32's max (gymnasium's "unbounded", e.g. CartPole's velocities) count as infinite
    span = np.where(np.isfinite(high - low) & (high - low < 1e30), high - low, 1.0)
    scale = torch.as_tensor(span, dtype=torch.float32, device=device)
    lo = torch.maximum(x0 - eps * scale, torch.as_tensor(low, dtype=torch.float32, device=device))
    hi = torch.minimum(x0 + eps * scale, torch.as_tensor(high, dtype=torch.float32, device=device))
    return _Input(key, x0, lo, hi, scale, False, space.dtype)


def _finish(inp: _Input, x: torch.Tensor) -> np.ndarray:
    """Back to the env's dtype: images rounded to whole grey levels inside the (whole-level) ball."""
    if inp.image:
        lo, hi = torch.round(inp.lo * 255.0), torch.round(inp.hi * 255.0)
        out = torch.minimum(torch.maximum(torch.round(x * 255.0), lo), hi)
        return out.to(torch.uint8).cpu().numpy()
    return torch.minimum(torch.maximum(x, inp.lo), inp.hi).cpu().numpy().astype(inp.dtype)


def _keys(space: gym.Space, sensor: str | None) -> list[str | None]:
    if isinstance(space, gym.spaces.Dict):
        return [sensor] if sensor is not None else list(space.spaces)
    return [None]


def _sub(space: gym.Space, key):
    return space if key is None else space.spaces[key]


def _labels(q0: torch.Tensor, target: int | None, labels: np.ndarray | None) -> torch.Tensor:
    """The action each row is pushed towards (targeted) or away from (untargeted)."""
    n_actions = q0.shape[1]
    if target is not None:
        if not 0 <= target < n_actions:
            raise PixelpilotError(
                f"target={target} is not an action (the agent has {n_actions}); pick 0..{n_actions - 1}"
            )
        return torch.full((q0.shape[0],), int(target), device=q0.device, dtype=torch.long)
    if labels is not None:
        return torch.as_tensor(np.asarray(labels), device=q0.device, dtype=torch.long)
    return q0.argmax(dim=1)


def _random_start(inputs, eps: float, gen: np.random.Generator, device) -> list[torch.Tensor]:
    """A uniform start inside the eps-ball (and the space's bounds) of each input."""
    out = []
    for i in inputs:
        noise = torch.as_tensor(gen.uniform(-1, 1, tuple(i.x0.shape)), dtype=torch.float32, device=device)
        out.append(torch.minimum(torch.maximum(i.x0 + noise * eps * i.scale, i.lo), i.hi))
    return out


@dataclass(frozen=True)
class PGD:
    """One PGD attack's settings: the eps-ball (a fraction of each input's range), the number of
    steps and their size (default 2.5 eps / steps), an optional target action (targeted: descend
    towards it), an optional sensor (a dict observation's key; the others are left untouched) and a
    random start inside the ball. FGSM is ``PGD(eps, steps=1, alpha=eps, random_start=False)``."""

    eps: float
    steps: int = 10
    alpha: float | None = None
    target: int | None = None
    sensor: str | None = None
    random_start: bool = True


def perturb(net: torch.nn.Module, obs: Any, space: gym.Space, attack: PGD, rng: np.random.Generator | None = None,
            labels: np.ndarray | None = None) -> Any:
    """``attack`` (PGD, or FGSM) on a batch of observations.

    ``obs``: a batch (leading axis B) as the env emits it, an array or a dict of arrays. Returns the
    same structure; keys other than ``attack.sensor`` (when given) are returned untouched. ``labels``
    overrides the action the untargeted attack pushes away from (default: ``net``'s greedy action on
    the clean batch; transfer attacks pass the surrogate's own greedy action this way).
    """
    eps, steps, target = attack.eps, attack.steps, attack.target
    if eps < 0:
        raise ValueError("eps must be >= 0")
    device = next(net.parameters()).device
    keys = _keys(space, attack.sensor)
    is_dict = isinstance(space, gym.spaces.Dict)
    inputs = [_prepare(obs[k] if is_dict else obs, _sub(space, k), eps, device, k) for k in keys]
    if eps == 0 or all(torch.equal(i.lo, i.hi) for i in inputs):
        return {k: v.copy() for k, v in obs.items()} if is_dict else obs.copy()
    fixed = (
        {k: torch.as_tensor(np.ascontiguousarray(v), device=device) for k, v in obs.items() if k not in keys}
        if is_dict
        else {}
    )
    alpha = (2.5 * eps / steps) if attack.alpha is None else attack.alpha

    def q_of(xs: list[torch.Tensor]) -> torch.Tensor:
        if is_dict:
            return net({**fixed, **{i.key: x for i, x in zip(inputs, xs)}})
        return net(xs[0])

    was_training = net.training
    grads_on = [p.requires_grad for p in net.parameters()]
    net.eval()
    net.requires_grad_(False)  # gradients w.r.t. the input only: ~12 % faster, and no .grad left behind
    try:
        xs = [i.x0.clone() for i in inputs]
        with torch.no_grad():
            q0 = q_of(xs)
        labels_t = _labels(q0, target, labels)
        sign = -1.0 if target is not None else 1.0  # targeted: descend towards the target
        if attack.random_start:
            xs = _random_start(inputs, eps, rng or np.random.default_rng(), device)
        with torch.enable_grad():
            for _ in range(steps):
                xs = [x.detach().requires_grad_(True) for x in xs]
                loss = F.cross_entropy(q_of(xs), labels_t, reduction="sum")
                grads = torch.autograd.grad(loss, xs)
                xs = [
                    torch.minimum(torch.maximum(x.detach() + sign * alpha * i.scale * g.sign(), i.lo), i.hi)
                    for x, g, i in zip(xs, grads, inputs)
                ]
    finally:
        net.train(was_training)
        for p, on in zip(net.parameters(), grads_on):
            p.requires_grad_(on)
    if not is_dict:
        return _finish(inputs[0], xs[0])
    out = {k: v.copy() for k, v in obs.items()}
    for i, x in zip(inputs, xs):
        out[i.key] = _finish(i, x)
    return out


def fgsm(
    net: torch.nn.Module,
    obs: Any,
    space: gym.Space,
    eps: float,
    target: int | None = None,
    sensor: str | None = None,
    labels: np.ndarray | None = None,
) -> Any:
    return perturb(net, obs, space, PGD(eps, steps=1, alpha=eps, target=target, sensor=sensor, random_start=False),
                   labels=labels)


def q_margin(q: np.ndarray, action: np.ndarray | int) -> np.ndarray:
    """Q[a] - max_{b != a} Q[b] per row: > 0 when ``a`` is the greedy action."""
    q = np.asarray(q, np.float64)
    a = np.broadcast_to(np.asarray(action), (q.shape[0],))
    rows = np.arange(q.shape[0])
    own = q[rows, a]
    other = q.copy()
    other[rows, a] = -np.inf
    return own - other.max(axis=1)


class Attacker:
    """A batch attack bound to a network: ``attacker(batch) -> batch``. For ``transfer`` the
    network is the surrogate's and the untargeted label is the surrogate's own greedy action, so
    the attacked agent's network is never queried (black-box)."""

    def __init__(self, net: torch.nn.Module, space: gym.Space, params: dict, kind: str, seed: int = 0):
        self.net, self.space, self.kind = net, space, kind
        fg = kind == "fgsm"
        self.attack = PGD(params["eps"], steps=1 if fg else params["steps"],
                          alpha=params["eps"] if fg else params.get("alpha"), target=params.get("target"),
                          sensor=params.get("sensor"), random_start=False if fg else params.get("random_start", True))
        self.rng = np.random.default_rng(seed)

    def __call__(self, batch: Any) -> Any:
        return perturb(self.net, batch, self.space, self.attack, self.rng)


def _same_space(a: gym.Space, b: gym.Space) -> bool:
    if isinstance(a, gym.spaces.Dict) and isinstance(b, gym.spaces.Dict):
        return set(a.spaces) == set(b.spaces) and all(_same_space(a[k], b[k]) for k in a.spaces)
    return getattr(a, "shape", None) == getattr(b, "shape", None) and getattr(a, "dtype", None) == getattr(
        b, "dtype", None
    )


def make_attacker(spec, policy, space: gym.Space, seed: int = 0) -> Attacker:
    """The batch attacker of an fgsm/pgd/transfer spec: white-box on ``policy.network`` (the network its actions come from) or, for
    transfer, on the surrogate run's network (loaded from ``surrogate=RUN_DIR``)."""
    if spec.kind == "transfer":
        surrogate = load_policy(spec["surrogate"])
        env = make_env(surrogate.config.env, evaluation=True)
        try:
            s_space = env.observation_space
        finally:
            env.close()
        if not _same_space(s_space, space):
            raise PixelpilotError(
                f"attack {spec.text!r}: the surrogate's observations {s_space} differ from the "
                f"agent's {space}; train the surrogate on the same env"
            )
        return Attacker(surrogate.network, space, spec.params, "transfer", seed)
    if policy is None or not hasattr(policy, "learner"):
        raise PixelpilotError(
            f"attack {spec.text!r} is white-box and needs the agent's Q-network; "
            "pass a Policy from pixelpilot.evaluation.evaluate.load_policy"
        )
    learner = policy.learner  # the network its actions come from: the symmetry average where it acts on one
    return Attacker(getattr(learner, "acting_q", learner.q), space, spec.params, spec.kind, seed)
