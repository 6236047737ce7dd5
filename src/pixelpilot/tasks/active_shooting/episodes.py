"""The evaluation of ``pixelpilot run active-shooting``: DRL, stay and the scripted controller on the
same seeded episodes of each split, played by the rollout engine.

Episode i of a split is reset with ``eval_seed + i`` for every policy, so the three fly from the same
start poses towards the same person (the env draws person, headings and start offset from the seed).
The stay and scripted policies read the env's ground truth (they ignore the pixels, so their episodes
run with the camera off: ~0.1 ms a step instead of a render, same episodes; the report's frames are
drawn on demand). A :class:`Recorder` callback keeps what the report draws: the first and last
frame of the first episode of each person, and the drone's path (in the person's frame) of the first
few episodes, and where each episode ended in the person's frame (for :func:`held_shots`).

How the episodes end (:func:`end_kind`, :func:`ends_summary`) and where the agent holds its shot per
person (:func:`held_shots`) are in each split's metrics and the report, so that a run says where its
distance error comes from (timeouts outside the zone, a lost face, ...) without a replay script.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pixelpilot.config import RunConfig, config_from_dict
from pixelpilot.envs import make_env
from pixelpilot.evaluation.rollout import Episodes, rollout
from pixelpilot.evaluation.evaluate import load_policy
from pixelpilot.evaluation.stats import bootstrap_ci
from pixelpilot.tasks.active_shooting.config import ActiveShootingTaskConfig, split_env
from pixelpilot.tasks.active_shooting.face import load_face_detector
from pixelpilot.tasks.active_shooting.face_finder import DetectedFaceViews
from pixelpilot.worlds.active_shooting.baselines import ScriptedController, stay_policy

POLICIES = ("drl", "stay", "scripted")
# with a face detector (task.face_detector, env.kwargs.face_view > 0): "drl" plays on the face view the
# detector finds, and this one on the view cut around the face's true place (its upper bound)
TRUE_VIEW = "drl_true_view"


def person_frame(truth, pos: np.ndarray) -> tuple[float, float, float]:
    """``pos`` relative to the target viewpoint fp: (along the face normal, away from the face; across,
    to the person's left; up), metres."""
    n = truth.normal
    across = np.array([-n[1], n[0], 0.0])
    v = np.asarray(pos) - truth.target
    return float(v @ n), float(v @ across), float(v[2])


# How an episode ended, in the order the checks are made (several failures can hold at once: the first
# counts). The last two are the step limit, inside or outside the shot zone (d1, theta1).
END_KINDS = ("collision", "face lost", "theta > theta2", "d > d2", "step limit, in the zone",
             "step limit, outside the zone")


def end_kind(info: dict, length: int, max_steps: int, theta2: float, d2: float) -> str:
    """Which of :data:`END_KINDS` ended an episode with final ``info`` after ``length`` steps."""
    if length < max_steps:
        if info.get("collision"):
            return "collision"
        if not info.get("face_in_frame", True):
            return "face lost"
        if info.get("angle_error", 0.0) > theta2:
            return "theta > theta2"
        if info.get("distance_error", 0.0) > d2:
            return "d > d2"
    return "step limit, in the zone" if info.get("in_zone") else "step limit, outside the zone"


def ends_summary(kinds: list[str], d: np.ndarray) -> dict:
    """Per end kind that occurred: episodes, their share, their mean final distance error and their
    share of the summed distance error (what the mean error would lose without them)."""
    d = np.asarray(d, dtype=np.float64)
    kinds_a = np.asarray(kinds, dtype=object)
    total = float(d.sum())
    out = {}
    for k in END_KINDS:
        sel = kinds_a == k
        if sel.any():
            out[k] = {"episodes": int(sel.sum()), "share": float(sel.mean()),
                      "mean_distance_error": float(d[sel].mean()),
                      "share_of_error": float(d[sel].sum() / total) if total > 0 else 0.0}
    return out


def held_shots(people: list[str], offsets: np.ndarray, kinds: list[str]) -> dict:
    """Per person, over the episodes that ran to the step limit (the shot the agent chose to hold):
    the median final offset from fp along the face normal (+ = too far), the median of its size across
    (either side) and the median up (+ = above), metres (:func:`person_frame`)."""
    offsets = np.asarray(offsets, dtype=np.float64).reshape(-1, 3)
    held = np.array([k.startswith("step limit") for k in kinds], dtype=bool)
    people_a = np.asarray(people, dtype=object)
    out = {}
    for p in sorted(set(people)):
        sel = held & (people_a == p)
        if sel.any():
            o = offsets[sel]
            out[str(p)] = {"episodes": int(sel.sum()), "along_median": float(np.median(o[:, 0])),
                           "across_abs_median": float(np.median(np.abs(o[:, 1]))),
                           "up_median": float(np.median(o[:, 2]))}
    return out


@dataclass
class Recorder:
    """Rollout callback: first/last frames per person and top-down paths of the first episodes."""

    envs: list
    paths_for: int = 8
    frames: dict[str, dict] = field(default_factory=dict)   # person -> {episode, first, last, d}
    paths: dict[int, list] = field(default_factory=dict)    # episode -> [(along, across, up, yaw rel)]
    end_offsets: dict[int, tuple] = field(default_factory=dict)   # episode -> final (along, across, up)
    _truth: dict[int, object] = field(default_factory=dict)

    def _pose(self, slot: int, episode: int) -> None:
        t = self.envs[slot].unwrapped.ground_truth()
        if episode not in self._truth:
            self._truth[episode] = t
        ref = self._truth[episode]
        face_yaw = float(np.arctan2(-ref.normal[1], -ref.normal[0]))   # the yaw that looks at the face
        rel = float(np.angle(np.exp(1j * (t.yaw - face_yaw))))
        self.paths[episode].append((*person_frame(ref, t.position), rel))

    def on_reset(self, slot: int, episode: int, obs, info: dict) -> None:
        person = info["person"]
        if person not in self.frames:
            self.frames[person] = {"episode": episode, "first": self.envs[slot].unwrapped.render(),
                                   "d0": float(info["distance_error"])}
        if episode < self.paths_for:
            self.paths[episode] = []
            self._pose(slot, episode)

    def on_step(self, slot: int, episode: int, seen, action: int, reward: float, info: dict) -> None:
        if episode in self.paths:
            self._pose(slot, episode)

    def on_end(self, slot: int, episode: int, info: dict) -> None:
        t = self.envs[slot].unwrapped.ground_truth()
        self.end_offsets[episode] = person_frame(t, t.position)
        entry = self.frames.get(info["person"])
        if entry is not None and entry["episode"] == episode:
            entry["last"] = self.envs[slot].unwrapped.render()
            entry["d"] = float(info["distance_error"])
            entry["theta"] = float(info["angle_error"])


def face_view_summary(views: DetectedFaceViews) -> dict:
    """How far the detected face view's centre was from the face (source px), over every view the
    agent acted on."""
    err = np.asarray(views.errors, dtype=np.float64)
    n = max(len(err), 1)
    return {"observations": int(len(err)), "centre_error_px_median": float(np.median(err)) if len(err) else None,
            "centre_error_px_p90": float(np.percentile(err, 90)) if len(err) else None,
            "share_within_8px": float((err <= 8).mean()) if len(err) else None,
            "share_within_2px": float((err <= 2).mean()) if len(err) else None,
            "detector_centre_error_px_median": (float(np.median(views.detector_errors))
                                                if views.detector_errors else None),
            "refined": views.refiner is not None,
            "miss_rate": views.misses / n, "detector_ms_per_frame": 1e3 * views.detect_s / n}


def split_metrics(ep: Episodes, settings, end_offsets: dict | None = None) -> dict:
    """Paper Table 2's figures (and more) of one policy on one split; ``settings``: the env's
    (``max_steps``, ``theta2``, ``d2``); ``end_offsets``: episode -> final offset from fp
    (:class:`Recorder`), for :func:`held_shots`."""
    max_steps = settings.max_steps
    r = ep.returns
    lo, hi = bootstrap_ci(r)
    d = np.array([m.get("mean_distance_error", np.nan) for m in ep.metrics])
    dlo, dhi = bootstrap_ci(d)
    person = np.array([i["person"] for i in ep.final_infos])
    ended_early = ep.lengths < max_steps   # terminated: d > d2, theta > theta2, face lost or a collision
    out = {
        "episodes": int(r.size),
        "mean_distance_error": float(ep.summary.get("mean_distance_error", np.nan)),
        "distance_error_ci95": [dlo, dhi],
        "mean_angle_error": float(ep.summary.get("mean_angle_error", np.nan)),
        "mean_reward": float(r.mean()), "reward_ci95": [lo, hi],
        "success_rate": float(ep.summary.get("success_rate", 0.0)),
        "collision_rate": float(ep.summary.get("collision_rate", 0.0)),
        "failure_rate": float(ended_early.mean()),
        "mean_steps": float(ep.lengths.mean()),
        "action_distribution": ep.action_distribution(9).tolist(),
        "per_person_distance_error": {str(p): float(d[person == p].mean()) for p in sorted(set(person))},
    }
    kinds = [end_kind(i, int(n), max_steps, settings.theta2, settings.d2)
             for i, n in zip(ep.final_infos, ep.lengths)]
    out["ends"] = ends_summary(kinds, d)
    if end_offsets is not None:
        offsets = np.array([end_offsets[e] for e in range(len(kinds))])
        out["held_shots"] = held_shots(list(person), offsets, kinds)
    return out


def evaluate_split(cfg: RunConfig, task: ActiveShootingTaskConfig, policy, split: str, say=print,
                   face_model=None) -> tuple[dict, dict]:
    """One split's metrics ``{policy: {...}}`` and recorders ``{policy: Recorder}`` (see
    :func:`evaluate_policies`)."""
    seeds = [task.eval_seed + i for i in range(task.eval_episodes)]
    true_n = min(task.true_view_episodes, len(seeds))
    names = POLICIES + ((TRUE_VIEW,) if face_model is not None and true_n else ())
    metrics: dict = {}
    recorders: dict = {}
    env_cfg = split_env(cfg.env, split)
    envs = [make_env(env_cfg, evaluation=True) for _ in range(min(task.eval_num_envs, len(seeds)))]
    # one batched detector pass over the lockstep episodes' frames (a rollout callback)
    detected = None if face_model is None else DetectedFaceViews(envs, face_model.detector,
                                                                 task.face_detector.threshold, face_model.refiner)
    try:
        settings = envs[0].unwrapped.settings
        scripted = ScriptedController(settings, task.scripted_angle_weight, task.scripted_margin)
        actors = {
            "drl": lambda batch, slots, infos: policy.act(batch),
            TRUE_VIEW: lambda batch, slots, infos: policy.act(batch),
            "stay": lambda batch, slots, infos: np.array(
                [stay_policy(envs[s].unwrapped.ground_truth()) for s in slots]),
            "scripted": lambda batch, slots, infos: np.array(
                [scripted(envs[s].unwrapped.ground_truth()) for s in slots]),
        }
        for name in names:
            rec = Recorder(envs, paths_for=task.trajectory_episodes)
            for e in envs:   # stay and scripted read the ground truth: no camera frames to render
                e.unwrapped.camera_on = name in ("drl", TRUE_VIEW)
            on_detected = name == "drl" and detected is not None
            ep = rollout(envs, actors[name], seeds[:true_n] if name == TRUE_VIEW else seeds,
                         [detected, rec] if on_detected else [rec])
            m = metrics[name] = split_metrics(ep, settings, rec.end_offsets)
            if on_detected:
                m["face_view"] = face_view_summary(detected)
                if TRUE_VIEW in names:   # on the episodes the true view plays, to compare like with like
                    first = [x.get("mean_distance_error", np.nan) for x in ep.metrics[:true_n]]
                    m["face_view"]["mean_distance_error_first"] = float(np.mean(first))
                    m["face_view"]["first_episodes"] = true_n
            m["seconds"] = round(ep.seconds, 1)
            rec.envs = []            # the recorder outlives the envs (and crosses processes)
            recorders[name] = rec
            say(f"{split} people, {name}: distance error {m['mean_distance_error']:.3f} m, angle error "
                f"{m['mean_angle_error']:.3f} rad, success {m['success_rate']:.3f}, reward "
                f"{m['mean_reward']:.0f} ({ep.seconds:.0f} s)")
    finally:
        for e in envs:
            e.close()
    return metrics, recorders


def _split_job(cfg_data: dict, task_data: dict, run_dir: str, checkpoint: str, face_dir: str | None, split: str,
               quiet: bool, threads: int) -> tuple[dict, dict]:
    """:func:`evaluate_split` in a worker process: the policy and the face detector loaded from disk."""
    import torch  # deferred: heavy

    torch.set_num_threads(threads)
    cfg = config_from_dict(cfg_data, source="active-shooting evaluation")
    task = ActiveShootingTaskConfig(**task_data)
    face_model = load_face_detector(Path(face_dir), task.face_detector) if face_dir else None
    say = (lambda *a, **k: None) if quiet else print
    return evaluate_split(cfg, task, load_policy(run_dir, checkpoint=checkpoint), split, say, face_model)


def evaluate_policies(cfg: RunConfig, task: ActiveShootingTaskConfig, policy, say=print,
                      face_model=None, workers: dict | None = None) -> tuple[dict, dict]:
    """Metrics ``{policy: {split: {...}}}`` and recorders ``{policy: {split: Recorder}}``. With a
    ``face_model`` (:class:`FaceModels`: a trained face detector and its refiner) DRL plays on the detected face view, and ``TRUE_VIEW``
    on the true one; ``metrics["drl"][split]["face_view"]`` then says how far the detected crops were
    from the face.

    ``workers`` (``run_dir``, ``checkpoint``, ``face_dir``, ``quiet``, ``threads``): with
    ``task.eval_workers`` > 1, the splits play in that many processes at once (each loads the policy
    and the detector from those folders); the figures are the same as in one process."""
    splits = list(task.eval_splits)
    results: dict[str, tuple[dict, dict]] = {}
    n = min(task.eval_workers, len(splits))
    if workers is not None and n > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        say(f"evaluating the {', '.join(splits)} people in {n} processes ...")
        data = cfg.model_dump(mode="json")
        with ProcessPoolExecutor(n, mp_context=mp.get_context("spawn")) as pool:
            jobs = {split: pool.submit(_split_job, data, task.model_dump(mode="json"), str(workers["run_dir"]),
                                       workers["checkpoint"], workers.get("face_dir"), split,
                                       bool(workers.get("quiet")), int(workers.get("threads", 1)))
                    for split in splits}
            results = {split: job.result() for split, job in jobs.items()}
    else:
        results = {split: evaluate_split(cfg, task, policy, split, say, face_model) for split in splits}
    metrics: dict = {}
    recorders: dict = {}
    for split in splits:
        m, r = results[split]
        for name in m:
            metrics.setdefault(name, {})[split] = m[name]
            recorders.setdefault(name, {})[split] = r[name]
    return metrics, recorders


__all__ = ["END_KINDS", "POLICIES", "TRUE_VIEW", "Recorder", "end_kind", "ends_summary", "evaluate_policies",
           "evaluate_split", "face_view_summary", "held_shots", "person_frame", "split_metrics"]
