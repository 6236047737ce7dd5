"""Checkpoints: safetensors weights + JSON state; loading never unpickles code.

runs/<name>/checkpoints/step_000010000/
    model.safetensors       online and target network weights
    optimizer.safetensors   the optimizer's tensors
    state.json              counters, RNG states, optimizer hyperparameters, config digest
    replay/                 raw .npy arrays (optional, see train.save_replay)
runs/<name>/checkpoints/latest.json   {"step": ..., "path": "step_000010000"}

Each checkpoint is written into a temporary folder, then renamed; latest.json is replaced atomically
afterwards, so a run killed at any moment always has a complete checkpoint to resume from.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from pixelpilot.config import RunConfig, config_from_dict, parse_yaml
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write_json


def saved_config(run_dir: str | Path) -> RunConfig:
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise PixelpilotError(f"{run_dir} is not a pixelpilot run (no config.yaml); pass a runs/<name> folder")
    return config_from_dict(parse_yaml(path.read_text(), str(path)), str(path))


def config_digest(cfg_dict: dict) -> str:
    return hashlib.sha256(json.dumps(cfg_dict, sort_keys=True).encode()).hexdigest()[:16]


def _optimizer_split(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    sd = opt.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    plain: dict[str, dict[str, Any]] = {}
    for pid, st in sd["state"].items():
        for name, val in st.items():
            if torch.is_tensor(val):
                tensors[f"{pid}.{name}"] = val.detach().cpu().contiguous()
            else:
                plain.setdefault(str(pid), {})[name] = val
    groups = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()} for g in sd["param_groups"]]
    return tensors, {"param_groups": groups, "plain_state": plain}


def _optimizer_join(tensors: dict[str, torch.Tensor], meta: dict) -> dict:
    state: dict[int, dict[str, Any]] = {}
    for key, val in tensors.items():
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = val
    for pid, st in meta["plain_state"].items():
        state.setdefault(int(pid), {}).update(st)
    groups = []
    for g in meta["param_groups"]:
        g = dict(g)
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
        groups.append(g)
    return {"state": state, "param_groups": groups}


class Checkpointer:
    def __init__(self, run_dir: Path, keep: int = 2):
        self.dir = Path(run_dir) / "checkpoints"
        self.keep = keep

    def save(self, step: int, model: dict[str, torch.Tensor], optimizer: torch.optim.Optimizer,
             state: dict, replay=None) -> Path:
        name = f"step_{step:012d}"
        final = self.dir / name
        tmp = self.dir / f".tmp-{name}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        save_file({k: v.detach().cpu().contiguous() for k, v in model.items()}, str(tmp / "model.safetensors"))
        opt_tensors, opt_meta = _optimizer_split(optimizer)
        save_file(opt_tensors, str(tmp / "optimizer.safetensors"))
        state = {**state, "optimizer": opt_meta, "has_replay": replay is not None}
        (tmp / "state.json").write_text(json.dumps(state, indent=1))
        if replay is not None:
            replay.save(tmp / "replay")
        if final.exists():
            shutil.rmtree(final)
        tmp.rename(final)
        atomic_write_json(self.dir / "latest.json", {"step": step, "path": name})
        self._prune(keep_name=name)
        return final

    def save_best(self, step: int, model: dict[str, torch.Tensor], mean_return: float) -> Path:
        """Weights with the best evaluation return so far: checkpoints/best/{model.safetensors,best.json}."""
        final = self.dir / "best"
        tmp = self.dir / ".tmp-best"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        save_file({k: v.detach().cpu().contiguous() for k, v in model.items()}, str(tmp / "model.safetensors"))
        (tmp / "best.json").write_text(json.dumps({"step": step, "mean_return": mean_return}))
        old = self.dir / ".old-best"
        shutil.rmtree(old, ignore_errors=True)
        if final.exists():
            final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)
        return final

    def _prune(self, keep_name: str) -> None:
        ckpts = sorted(p for p in self.dir.glob("step_*") if p.is_dir())
        for p in ckpts[:-self.keep]:
            if p.name != keep_name:
                shutil.rmtree(p, ignore_errors=True)

    def latest(self) -> Path:
        pointer = self.dir / "latest.json"
        if not pointer.is_file():
            raise PixelpilotError(f"no checkpoint in {self.dir}; train first or pass the run folder "
                                  "that holds checkpoints/latest.json")
        try:
            path = self.dir / json.loads(pointer.read_text())["path"]
        except (ValueError, KeyError):
            raise PixelpilotError(f"{pointer} is corrupt; delete it and resume from a step_* folder") from None
        if not path.is_dir():
            raise PixelpilotError(f"{pointer} names {path.name}, which is missing; the run folder is damaged")
        return path

    def load_best(self) -> tuple[dict[str, torch.Tensor], int]:
        path = self.dir / "best"
        if not (path / "best.json").is_file():
            raise PixelpilotError(f"{self.dir.parent} has no best checkpoint; train with eval.interval > 0 "
                                  "or evaluate the latest one")
        try:
            return load_file(str(path / "model.safetensors")), int(json.loads((path / "best.json").read_text())["step"])
        except (OSError, SafetensorError, ValueError, KeyError) as exc:
            raise PixelpilotError(f"checkpoint {path} is missing or corrupt ({type(exc).__name__}); "
                                  "evaluate the latest checkpoint or retrain") from None

    @staticmethod
    def load(path: Path, device: torch.device | str = "cpu") -> tuple[dict[str, torch.Tensor], dict, dict]:
        """(model tensors, optimizer state dict, state) of one checkpoint folder."""
        try:
            model = load_file(str(path / "model.safetensors"), device=str(device))
            opt_tensors = load_file(str(path / "optimizer.safetensors"), device=str(device))
            state = json.loads((path / "state.json").read_text())
        except (OSError, SafetensorError, ValueError) as exc:
            raise PixelpilotError(f"checkpoint {path} is missing or corrupt ({type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0] if str(exc) else ''}); resume from an "
                                  "earlier checkpoint or retrain") from None
        return model, _optimizer_join(opt_tensors, state["optimizer"]), state
