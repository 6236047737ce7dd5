"""What every task shares: training a config with its hooks, and the task folder's layout.

``pixelpilot run TASK --out DIR`` keeps its trained run in ``DIR/run/`` (see
:mod:`pixelpilot.runs.folder`) and writes metrics.json, report.md and figures into ``DIR``.
"""

from __future__ import annotations

from pathlib import Path

from pixelpilot.config import RunConfig
from pixelpilot.core.io import atomic_write_text
from pixelpilot.dreams.learned import dream_hooks
from pixelpilot.envs import make_env
from pixelpilot.evaluation.evaluate import run_episodes
from pixelpilot.evaluation.record import VideoRequest
from pixelpilot.reporting.video import video_markdown
from pixelpilot.robustness.defenses import defense_hooks
from pixelpilot.runs.folder import find_run
from pixelpilot.training.hooks import TrainHooks
from pixelpilot.training.loop import TrainResult, train


def hooks_for(cfg: RunConfig, sleep=None, on_row=None, wrap_env=None, run_dir: Path | None = None) -> TrainHooks:
    """The training hooks a config asks for: its ``defense:`` and ``dream:`` sections (the world model
    lives in ``run_dir``), plus an optional sleep phase, an optional listener of logged rows (a sweep's
    reporter) and an optional training-env wrapper (a task's sensor front end; a defense's augmentation
    wraps outside it)."""
    hooks = dream_hooks(cfg, run_dir, defense_hooks(cfg, TrainHooks(sleep=sleep, on_row=on_row)))
    if wrap_env is not None:
        outer = hooks.wrap_env
        hooks.wrap_env = wrap_env if outer is None else (lambda envs: outer(wrap_env(envs)))
    return hooks


def train_config(cfg: RunConfig, run_dir: Path, resume: bool = False, quiet: bool = False,
                 sleep=None, on_row=None, wrap_env=None) -> TrainResult:
    return train(cfg, run_dir, resume=resume, quiet=quiet, hooks=hooks_for(cfg, sleep, on_row, wrap_env, run_dir))


def guide_summary(cfg: RunConfig) -> dict | None:
    """The config's guide: section as metrics.json records it (None: the learner explored alone)."""
    return None if cfg.guide is None else cfg.guide.model_dump(mode="json")


def guide_note(cfg: RunConfig) -> list[str]:
    """A report line saying that training was guided (none when it was not)."""
    g = cfg.guide
    if g is None:
        return []
    return [f"Training was guided by the world's `{g.policy}` policy (config `guide:`, not in the paper): each "
            f"env step took its action with probability {g.initial_fraction:g}, annealed to {g.final_fraction:g} "
            f"over {g.fraction_steps:,} env steps, and the DQN learned from those steps as from its own"
            + (f", plus DQfD's large-margin loss on them (weight {cfg.agent.demo_loss_weight:g}, margin "
               f"{cfg.agent.demo_margin:g})" if cfg.agent.demo_loss_weight > 0 else "")
            + ". Every evaluation here runs the learner alone."]


def resumable(run_dir: Path) -> bool:
    """A task rerun on the same --out continues its run where it has one."""
    return (run_dir / "config.yaml").is_file()


def check_envs(cfg: RunConfig) -> None:
    """Build the training and evaluation envs once, so bad env arguments fail before any output."""
    for evaluation in (False, True):
        make_env(cfg.env, evaluation=evaluation).close()


VIDEO_CONTENT = ("what the agent sees, the world's view, the action, the reward and the world's metrics at every "
                 "step. Each GIF is the first steps; click it for the whole MP4.")


def task_videos(policy, cfg: RunConfig, out: Path, recorded: VideoRequest | None = None) -> tuple[list[dict], list[str]]:
    """``eval.video_episodes`` episodes as OUT/videos, and the report's lines that show them (GIFs linked
    to the MP4s). The runner calls it for every task (:func:`pixelpilot.tasks.runner.run_task`); ``cfg``:
    the config the policy trained. ``recorded``: the request the task's evaluation was handed: where its
    rollout took it, those are its own first episodes, recorded as it played them; else the first
    evaluation seeds of the evaluation env, played now."""
    n = cfg.eval.video_episodes
    if n == 0:
        return [], []
    if recorded is not None and recorded.videos is not None:
        videos = recorded.finish()
        caption = (f"The first {len(videos)} episodes of the task's own evaluation (`eval.video_episodes`), recorded "
                   f"as it played them: {VIDEO_CONTENT}")
        return videos, video_markdown(videos, "videos", caption)
    m = run_episodes(policy, cfg, n, cfg.eval.seed, cfg.agent.eval_epsilon, video=n, video_dir=Path(out) / "videos")
    caption = f"The first {n} evaluation episodes (`eval.video_episodes`): {VIDEO_CONTENT}"
    return m["videos"], video_markdown(m["videos"], "videos", caption)


def dream_lines(run_dir: Path, out: Path) -> list[str]:
    """The report's lines for a run that dreamt in a world model (``dream:``): the picture of real frames
    beside dreamed continuations and a link to the run's ``dream/report.md``; none without one."""
    page = Path(run_dir) / "dream" / "report.md"
    if not page.is_file():
        return []
    rel = page.parent.relative_to(out) if page.parent.is_relative_to(out) else page.parent
    lines = ["## World-model dreams", "",
             f"The world model this run dreamt in: its held-out errors at every refit, the dream steps and seconds "
             f"are on [its page]({rel}/report.md)."]
    if (page.parent / "continuations.png").is_file():
        lines += ["", f"![real frames beside dreamed continuations]({rel}/continuations.png)", "",
                  "For held-out real states of the last refit: the real frames (upper row of each pair) and the model's "
                  "continuation under the same actions (lower row)."]
    return lines


def append_to_report(report: Path, lines: list[str]) -> None:
    """``lines`` at the end of a written report.md (rewritten whole: a killed run leaves the old one)."""
    if lines and report.is_file():
        atomic_write_text(report, report.read_text().rstrip("\n") + "\n\n" + "\n".join(lines).rstrip("\n") + "\n")


__all__ = ["append_to_report", "check_envs", "dream_lines", "find_run", "guide_note", "guide_summary", "hooks_for", "resumable", "task_videos",
           "train_config"]
