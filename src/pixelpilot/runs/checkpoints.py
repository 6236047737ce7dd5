"""Checkpoints: safetensors weights + JSON state; loading never unpickles code.

runs/<name>/checkpoints/step_000010000/
    model.safetensors       online and target network weights
    optimizer.safetensors   the optimizer's tensors
    state.json              counters, RNG states, optimizer hyperparameters, config digest
    replay/                 raw .npy arrays (optional, see train.save_replay)
runs/<name>/checkpoints/latest.json   {"step": ..., "path": "step_000010000"}
runs/<name>/checkpoints/best/         model-<step>.safetensors + best.json {"step", "mean_return", "file"[, "picked_by"]}

A save never deletes before the new checkpoint is in place: the checkpoint is written into a
temporary folder, every file and the folder are fsynced, the folder is renamed in, then latest.json
is replaced atomically, and only then are older checkpoints pruned (never the one latest.json
names). A run killed at any point of a save has a complete checkpoint to resume from: the old one
or the new one (a kill between the rename and latest.json leaves the new folder unnamed; resume
finds the newest complete step folder when latest.json is missing).

Every file read here is untrusted: JSON files are checked for type, shape and range, latest.json and
best.json may only name a folder or file inside this run's checkpoints, and weights must be finite.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import re
import shutil
from pathlib import Path
from typing import Annotated, Any

import torch
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from safetensors import SafetensorError
from safetensors.torch import load as load_bytes
from safetensors.torch import save_file

from pixelpilot.config import RunConfig, code_modules, config_from_dict, parse_yaml
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.faults import fault
from pixelpilot.core.trust import check_module
from pixelpilot.core.io import (
    MIB,
    atomic_write,
    atomic_write_json,
    follow_umask,
    fsync_dir,
    fsync_tree,
    naming,
    read_bytes,
    read_json,
    read_text,
    refuse_link,
)

STEP_DIR = re.compile(r"^step_(\d{12})(?:-(\d{1,6}))?$")  # step_000000010000, or -1.. for a re-save
BEST_FILE = re.compile(r"^model(?:-\d{1,15})?\.safetensors$")
CONFIG_MAX_BYTES = 1 * MIB
WEIGHTS_MAX_BYTES = 64 * 1024 * MIB
LINK_FIX = "replace the link with the run's own file or folder, or retrain"


def saved_config(run_dir: str | Path) -> RunConfig:
    """A run's config.yaml, checked: no link, not empty, and (unless trusted) no code outside pixelpilot."""
    path = Path(run_dir) / "config.yaml"
    refuse_link(path, "run config", LINK_FIX)
    if not path.is_file():
        raise PixelpilotError(f"{run_dir} is not a pixelpilot run (no config.yaml); pass a runs/<name> folder")
    fix = "restore the run's config.yaml or retrain"
    data = parse_yaml(read_text(path, "run config", fix, CONFIG_MAX_BYTES, follow=False), str(path))
    if not data:  # an empty file would load as every default: a different run, not this one
        raise PixelpilotError(f"run config {path} is empty; {fix}")
    cfg = config_from_dict(data, str(path))
    check_config_code(cfg, path)
    return cfg


def check_config_code(cfg: RunConfig, source: Path) -> None:
    """A loaded run imports no code outside pixelpilot and gymnasium unless trusted (core.trust)."""
    for key, module in code_modules(cfg):
        check_module(module, key, str(source))


def save_tensors(tensors: dict[str, torch.Tensor], path: Path) -> None:
    """safetensors' own writer, then the mode the umask gives (it creates its files 0600). A write the
    file system refuses (a full disk) is an OSError naming the file, as Python's own writes are."""
    try:
        save_file(tensors, str(path))
    except SafetensorError as exc:
        text = str(exc)
        code = next((c for c in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT) if os.strerror(c) in text), errno.EIO)
        raise OSError(code, os.strerror(code), str(path)) from None
    follow_umask(path)


def check_no_links(folder: Path, what: str) -> None:
    """Nothing in a checkpoint folder (weights, state, replay arrays) may be a symbolic link."""
    refuse_link(folder, what, LINK_FIX)
    for p in folder.rglob("*"):
        refuse_link(p, what, LINK_FIX)


# Keys added to the config after runs were saved without them, with the value they had then (the
# default): at that value they are left out of a run's identity, so a run saved before them resumes
# and re-evaluates (a config that sets them otherwise is another run). Section -> key -> default;
# "network" covers its per-key encoders as well.
ADDED_LATER = {"network": {"channels_last": False}, "defense": {"fail_safe_action": None}}


def _drop_added(section: dict, added: dict) -> None:
    for key, default in added.items():
        if key in section and section[key] == default:
            del section[key]
    for sub in section.get("encoders", {}).values() if isinstance(section.get("encoders"), dict) else ():
        if isinstance(sub, dict):
            _drop_added(sub, added)


def config_identity(cfg_dict: dict) -> dict:
    """What makes two configs the same run: everything but run-time choices (``train.device``,
    ``env.ray_actors``: how many processes step the same envs, ``eval.tensorboard_video``: what a
    periodic evaluation also logs, and ``eval.confirm_episodes``: how a task picks among the weights)."""
    ident = json.loads(json.dumps(cfg_dict))
    if isinstance(ident.get("train"), dict):
        ident["train"].pop("device", None)
    if isinstance(ident.get("eval"), dict):
        ident["eval"].pop("tensorboard_video", None)
        ident["eval"].pop("confirm_episodes", None)
    if isinstance(ident.get("env"), dict):
        ident["env"].pop("ray_actors", None)
    for name, added in ADDED_LATER.items():
        if isinstance(ident.get(name), dict):
            _drop_added(ident[name], added)
    return ident


def config_digest(cfg_dict: dict) -> str:
    return hashlib.sha256(json.dumps(cfg_dict, sort_keys=True).encode()).hexdigest()[:16]


def digest_matches(stored: str | None, cfg_dict: dict) -> bool:
    """The digest a checkpoint stored fits ``cfg_dict`` (digests of older runs included train.device)."""
    return stored is None or stored in (config_digest(config_identity(cfg_dict)), config_digest(cfg_dict))


# --------------------------------------------------------------------------- state.json's shape
NonNeg = Annotated[int, Field(ge=0, le=2**62)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid")


class _Counters(_Strict):
    """The checked form of training.loop.Counters (runs sits below training; a test keeps them in step)."""

    model_config = ConfigDict(strict=True, extra="ignore")
    env_steps: NonNeg
    vector_steps: NonNeg = 0
    episodes: NonNeg = 0
    updates: NonNeg = 0
    target_syncs: NonNeg = 0
    best_eval_return: Finite | None = None
    resumes: NonNeg = 0
    wall_clock_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    eval_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    shield_interventions: NonNeg = 0   # absent from checkpoints saved before the shield counted: none


class _Rng(_Strict):
    actions: dict[str, Any]
    torch: list[Annotated[int, Field(ge=0, le=255)]]


class _Optimizer(_Strict):
    param_groups: list[dict[str, Any]]
    plain_state: dict[Annotated[str, Field(pattern=r"^\d{1,6}$")], dict[str, Any]]


class _State(_Strict):
    model_config = ConfigDict(strict=True, extra="allow")
    counters: _Counters
    config_digest: str | None = None
    rng: _Rng
    recent_returns: list[Finite] = Field(default_factory=list)
    optimizer: _Optimizer
    has_replay: bool = False
    sleep: dict[str, Any] | None = None


def _shape_error(path: Path, exc: ValidationError) -> PixelpilotError:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"]) or "top level"
    return PixelpilotError(f"{path}: '{loc}': {err['msg']}; the checkpoint is damaged: resume from an earlier "
                           "one (delete this step folder and checkpoints/latest.json) or retrain")


def read_state(path: Path) -> dict:
    """A checkpoint's state.json, checked (counters are whole numbers >= 0, RNG states well formed)."""
    f = path / "state.json"
    raw = read_json(f, "checkpoint state", "resume from an earlier checkpoint or retrain", follow=False)
    try:
        _State.model_validate(raw)
    except ValidationError as exc:
        raise _shape_error(f, exc) from None
    m = STEP_DIR.match(path.name)
    steps = raw["counters"]["env_steps"]
    if m and int(m.group(1)) != steps:  # the folder is named by the step it saved: counters of another
        raise PixelpilotError(f"{f}: its counters say env step {steps:,} but the checkpoint is {path.name}; the "
                              "checkpoint is damaged: resume from an earlier one (delete this step folder and "
                              "checkpoints/latest.json) or retrain")
    return raw


def check_finite(tensors: dict[str, torch.Tensor], where: str, fix: str) -> None:
    for name, t in tensors.items():
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise PixelpilotError(f"{where}: tensor {name!r} holds NaN or infinite values; {fix}")


# --------------------------------------------------------------------------- optimizer <-> tensors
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


def _optimizer_join(tensors: dict[str, torch.Tensor], meta: dict, where: Path) -> dict:
    state: dict[int, dict[str, Any]] = {}
    for key, val in tensors.items():
        pid, _, name = key.partition(".")
        if not pid.isdigit() or not name:
            raise PixelpilotError(f"{where}/optimizer.safetensors: tensor {key!r} is not 'PARAM.NAME'; the "
                                  "checkpoint is damaged: resume from an earlier one or retrain")
        state.setdefault(int(pid), {})[name] = val
    for pid, st in meta["plain_state"].items():
        state.setdefault(int(pid), {}).update(st)
    groups = []
    for g in meta["param_groups"]:
        g = dict(g)
        if isinstance(g.get("betas"), list):
            g["betas"] = tuple(g["betas"])
        groups.append(g)
    return {"state": state, "param_groups": groups}


def _cpu(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu().contiguous() for k, v in tensors.items()}


def _finite_json(x: Any) -> Any:
    return x if not isinstance(x, float) or math.isfinite(x) else None


class Checkpointer:
    def __init__(self, run_dir: Path, keep: int = 2):
        self.dir = Path(run_dir) / "checkpoints"
        self.keep = keep
        self.note = ""  # how latest() found the checkpoint, when latest.json did not name it

    # ------------------------------------------------------------------ saving
    def _free_name(self, step: int) -> str:
        """``step_<step>``, unless that is the folder latest.json names (a re-save of one step)."""
        base = f"step_{step:012d}"
        try:
            named = self._pointer_target()
        except PixelpilotError:
            named = None
        name, k = base, 0
        while named is not None and name == named.name:
            k += 1
            name = f"{base}-{k}"
        return name

    def save(self, step: int, model: dict[str, torch.Tensor], optimizer: torch.optim.Optimizer,
             state: dict, replay=None) -> Path:
        model = _cpu(model)
        opt_tensors, opt_meta = _optimizer_split(optimizer)
        check_finite({**model, **opt_tensors}, f"training at step {step:,}",
                     f"the run diverged; the last checkpoint in {self.dir} is kept: lower agent.learning_rate "
                     "or set agent.max_grad_norm, then resume it or start a new run")
        name = self._free_name(step)
        final = self.dir / name
        tmp = self.dir / f".tmp-{name}"
        shutil.rmtree(tmp, ignore_errors=True)
        self._check_dir()
        tmp.mkdir(parents=True)
        try:
            save_tensors(model, tmp / "model.safetensors")
            save_tensors(opt_tensors, tmp / "optimizer.safetensors")
            state = {**state, "optimizer": opt_meta, "has_replay": replay is not None}
            with naming(final / "state.json"):
                (tmp / "state.json").write_text(json.dumps(state, indent=1, allow_nan=False), encoding="utf-8")
            if replay is not None:
                with naming(final / "replay"):
                    replay.save(tmp / "replay")
            fault("checkpoint.files_written")
            with naming(final):
                fsync_tree(tmp)
        except BaseException:  # a full disk, a file-size limit: no half-written folder is left behind
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        fault("checkpoint.fsynced")
        if final.exists():  # an unnamed leftover (a kill before latest.json named it): not the loadable one
            shutil.rmtree(final)
        tmp.rename(final)
        fsync_dir(self.dir)
        fault("checkpoint.renamed")
        atomic_write_json(self.dir / "latest.json", {"step": step, "path": name})
        fault("checkpoint.latest_written")
        self._prune(keep_name=name)
        fault("checkpoint.pruned")
        return final

    def save_best(self, step: int, model: dict[str, torch.Tensor], mean_return: float,
                  picked_by: dict[str, float] | None = None) -> Path:
        """Weights with the best evaluation so far (by return, or by ``picked_by``'s one metric):
        checkpoints/best/model-<step>.safetensors, named by best.json (replaced atomically after the
        weights are in place; older weights removed last)."""
        model = _cpu(model)
        check_finite(model, f"best checkpoint at step {step:,}", "the run diverged; lower agent.learning_rate")
        folder = self.dir / "best"
        self._check_dir()
        refuse_link(folder, "best checkpoint folder", LINK_FIX)
        folder.mkdir(parents=True, exist_ok=True)
        file = f"model-{step}.safetensors"
        atomic_write(folder / file, lambda p: save_tensors(model, p))
        fault("best.files_written")
        atomic_write_json(folder / "best.json", {"step": step, "mean_return": float(mean_return), "file": file,
                                                **({"picked_by": picked_by} if picked_by else {})})
        fault("best.pointer_written")
        for p in folder.iterdir():
            if p.name != file and p.name != "best.json":
                p.unlink() if p.is_file() else shutil.rmtree(p, ignore_errors=True)
        fsync_dir(folder)
        fault("best.pruned")
        return folder

    def _check_dir(self) -> None:
        """checkpoints/ must be this run's own folder: a link to another run's would be written and pruned."""
        refuse_link(self.dir, "checkpoint folder", LINK_FIX)

    def _step_dirs(self) -> list[Path]:
        """Complete checkpoint folders, oldest first (temporary folders start with '.')."""
        self._check_dir()
        if not self.dir.is_dir():
            return []
        found = []
        for p in self.dir.iterdir():
            m = STEP_DIR.match(p.name)
            if m:
                refuse_link(p, "checkpoint", LINK_FIX)
            if m and p.is_dir():
                found.append((int(m.group(1)), int(m.group(2) or 0), p))
        return [p for *_, p in sorted(found)]

    def _prune(self, keep_name: str) -> None:
        ckpts = self._step_dirs()
        for p in ckpts[:-self.keep]:
            if p.name != keep_name:
                shutil.rmtree(p, ignore_errors=True)
        fsync_dir(self.dir)

    # ------------------------------------------------------------------ loading
    def has_any(self) -> bool:
        self._check_dir()
        return (self.dir / "latest.json").is_file() or bool(self._step_dirs())

    def _pointer_target(self) -> Path | None:
        self._check_dir()
        pointer = self.dir / "latest.json"
        fix = "delete it to resume from the newest step_* folder"
        refuse_link(pointer, "checkpoint pointer", fix)
        if not pointer.is_file():
            return None
        raw = read_json(pointer, "checkpoint pointer", fix, max_bytes=64 * 1024, follow=False)
        name, step = raw.get("path"), raw.get("step")
        if not isinstance(name, str) or not STEP_DIR.match(name):
            raise PixelpilotError(f"{pointer}: 'path' must name a step_* folder of this run (got {name!r}); {fix}")
        if type(step) is not int or step != int(STEP_DIR.match(name).group(1)):
            raise PixelpilotError(f"{pointer}: 'step' must be the step of {name} (got {step!r}); {fix}")
        return self.dir / name

    def latest(self) -> Path:
        path = self._pointer_target()
        if path is None:
            dirs = self._step_dirs()
            if not dirs:
                raise PixelpilotError(f"no checkpoint in {self.dir}; train first or pass the run folder "
                                      "that holds checkpoints/latest.json")
            self.note = f"{self.dir / 'latest.json'} is missing; using the newest checkpoint {dirs[-1].name}"
            return dirs[-1]
        if not path.is_dir():
            raise PixelpilotError(f"{self.dir / 'latest.json'} names {path.name}, which is missing; delete "
                                  "latest.json to resume from the newest step_* folder")
        return path

    def load_best(self) -> tuple[dict[str, torch.Tensor], int]:
        path = self.dir / "best"
        pointer = path / "best.json"
        self._check_dir()
        if path.is_dir() or path.is_symlink():
            check_no_links(path, "best checkpoint")
        if not pointer.is_file():
            raise PixelpilotError(f"{self.dir.parent} has no best checkpoint; train with eval.interval > 0 "
                                  "or evaluate the latest one")
        fix = "evaluate the latest checkpoint (--checkpoint latest) or retrain"
        raw = read_json(pointer, "best checkpoint", fix, max_bytes=64 * 1024, follow=False)
        step, file = raw.get("step"), raw.get("file", "model.safetensors")
        if type(step) is not int or step < 0:
            raise PixelpilotError(f"{pointer}: 'step' must be a whole number >= 0 (got {step!r}); {fix}")
        if not isinstance(file, str) or not BEST_FILE.match(file):
            raise PixelpilotError(f"{pointer}: 'file' must name a model*.safetensors in {path} (got {file!r}); {fix}")
        model = _load_tensors(path / file, "cpu", fix)
        check_finite(model, f"checkpoint {path / file}", fix)
        return model, step

    @staticmethod
    def load(path: Path, device: torch.device | str = "cpu") -> tuple[dict[str, torch.Tensor], dict, dict]:
        """(model tensors, optimizer state dict, state) of one checkpoint folder, all checked."""
        fix = "resume from an earlier checkpoint or retrain"
        check_no_links(path, "checkpoint")
        model = _load_tensors(path / "model.safetensors", device, fix)
        check_finite(model, f"checkpoint {path}/model.safetensors", fix)
        opt_tensors = _load_tensors(path / "optimizer.safetensors", device, fix)
        check_finite(opt_tensors, f"checkpoint {path}/optimizer.safetensors", fix)
        state = read_state(path)
        return model, _optimizer_join(opt_tensors, state["optimizer"], path), state


def _load_tensors(file: Path, device: torch.device | str, fix: str) -> dict[str, torch.Tensor]:
    refuse_link(file, "checkpoint weights", LINK_FIX)
    if not file.is_file():
        raise PixelpilotError(f"checkpoint {file.parent} is missing or corrupt ({file.name} is missing); {fix}")
    data = read_bytes(file, "checkpoint weights", fix, WEIGHTS_MAX_BYTES, follow=False)  # O_NOFOLLOW
    try:
        return {k: v.to(device) for k, v in load_bytes(data).items()}
    except (OSError, SafetensorError, ValueError, RuntimeError) as exc:
        first = str(exc).splitlines()[0][:100] if str(exc) else ""
        raise PixelpilotError(f"checkpoint {file.parent} is missing or corrupt ({file.name}: {type(exc).__name__}"
                              f"{': ' + first if first else ''}); {fix}") from None


def load_state(run_dir: Path) -> dict:
    """state.json of the run's latest checkpoint (counters, RNG states, hook states)."""
    return read_state(Checkpointer(run_dir).latest())


def load_counters(run_dir: Path) -> dict:
    """The counters of the run's latest checkpoint (env steps, episodes, updates, wall clock)."""
    return load_state(run_dir)["counters"]
