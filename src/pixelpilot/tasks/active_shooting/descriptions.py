"""What the drone task's DRL saw and trained on, in words: the notes metrics.json and report.md carry."""

from __future__ import annotations

from pixelpilot.tasks.active_shooting.episodes import TRUE_VIEW


def face_view_note(cfg, face_summary: dict | None) -> str:
    """What DRL saw, in words (metrics.json and the report)."""
    fv = int(cfg.env.kwargs.get("face_view", 0) or 0)
    if not fv:
        return "the whole frame"
    where = ("found by the task's face detector (its upper bound, the view cut around the face's true place, "
             f"is the {TRUE_VIEW} row)" if face_summary else
             "cut around the face's true place (a perfect face detector: task.face_detector.enabled is false)")
    seen = f"the whole frame and a {fv} px face view of the {cfg.env.kwargs.get('face_view_source', 200)} px render, {where}"
    if cfg.env.kwargs.get("face_range"):
        seen += ("; and a rangefinder's reading along the ray through the view's centre (face_range, not in the "
                 "paper)")
        if "range" in cfg.network.encoders:
            seen += ", read through an MLP of its own (network.encoders.range)"
    return seen


def notes(settings, train_kwargs: dict) -> list[str]:
    s = settings
    shaping = {k: train_kwargs[k] for k in ("shaping", "shaping_angle", "shaping_gamma") if k in train_kwargs}
    listed = ", ".join(f"{k} {v:g}" for k, v in shaping.items())
    trained_on = "training reward: eq. 4 alone"
    if shaping.get("shaping") or shaping.get("shaping_angle"):
        trained_on = (f"training reward: eq. 4 plus the world's shaping ({listed}; not in the paper, see "
                      "worlds/active_shooting/settings.py); every evaluation: eq. 4 alone")
    return [
        trained_on,
        f"frames {s.size}x{s.size} RGB (paper 200x200); fovy {s.fovy:g} deg; target viewpoint fp "
        f"{s.shot_distance} m in front of the face along its normal (the paper gives no distance)",
        "theta (eq. 3) is the angle between the camera axis and the direction to the face; frontal-ness "
        "is measured by d, since fp lies on the face normal (pixelpilot/worlds/active_shooting/world.py)",
        f"start poses: fp plus an offset uniform in +-{s.start_box[0]} m along the normal, "
        f"+-{s.start_box[1]} m across, +-{s.start_box[2]} m up, pointing at the face (as the world draws "
        "them)",
        "mean distance error: d on an episode's last step, averaged over episodes (an episode that fails "
        "ends with its failing d); success: the last step inside d1 and theta1",
        "the DRL checkpoint is picked on periodic evaluations of the training people only; the test "
        "people are seen first here",
    ]
