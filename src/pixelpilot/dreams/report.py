"""The dream figure (issue 4): real frames beside dream samples, each sample titled with its parse."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pixelpilot.dreams.parse import ParseResult, count_reasons
from pixelpilot.worlds.navigation.layout import WorldSpec, frame_chw
from pixelpilot.reporting.plots import save_figure


def dream_grid_figure(real_frames: np.ndarray, dream_frames: np.ndarray, parse_results: Sequence[ParseResult],
                      path: str | Path, columns: int = 8, title: str | None = None,
                      spec: WorldSpec | None = None) -> Path:
    """Save a PNG: on the left ``real_frames`` (uint8 [N, 3, H, W]), in the middle ``dream_frames`` with
    ``parse_results`` (one per dream frame, from :func:`~pixelpilot.dreams.parse.parse_frames`), each
    titled ``ok`` (green) or its reject reason (red). With ``spec``, a third panel shows each valid
    sample's parsed layout as the dream world draws it (``frame_chw``: one agent, one goal, the red
    mask); rejected samples leave their cell empty. The suptitle gives the valid fraction and the count
    of each reason. Every panel has ``columns`` columns and as many rows as the larger set needs."""
    import matplotlib.pyplot as plt

    real, dream = np.asarray(real_frames), np.asarray(dream_frames)
    if len(parse_results) != len(dream):
        raise ValueError(f"{len(dream)} dream frames but {len(parse_results)} parse results")
    panels = 3 if spec is not None else 2
    rows = max(1, -(-max(len(real), len(dream)) // columns))
    gap = 1  # an empty column between panels
    width = panels * columns + (panels - 1) * gap
    fig, axes = plt.subplots(rows, width, figsize=(1.05 * width, 1.25 * rows + 0.9), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")

    def cell(panel: int, i: int):
        return axes[i // columns, panel * (columns + gap) + i % columns]

    for i, frame in enumerate(real):
        ax = cell(0, i)
        ax.imshow(frame.transpose(1, 2, 0), interpolation="nearest")
        if i == 0:
            ax.set_title("real", fontsize=8, loc="left")
    for i, (frame, res) in enumerate(zip(dream, parse_results)):
        ax = cell(1, i)
        ax.imshow(frame.transpose(1, 2, 0), interpolation="nearest")
        ax.set_title(res.reason, fontsize=7, color="tab:green" if res.ok else "tab:red")
        if spec is not None and res.layout is not None:
            ax = cell(2, i)
            ax.imshow(frame_chw(res.layout, spec).transpose(1, 2, 0), interpolation="nearest")
            ax.set_title(f"path {res.layout.meta.get('shortest_path', '?')}", fontsize=7)
    counts = count_reasons(list(parse_results))
    n = max(1, len(dream))
    summary = ", ".join(f"{k} {v}" for k, v in counts.items() if v and k != "ok")
    where = "left | dream samples (middle) | parsed layouts (right)" if spec is not None else \
        "left | dream samples (right)"
    head = (f"{title}\n" if title else "") + (f"real frames ({where}: {counts['ok']}/{len(dream)} = "
                                              f"{counts['ok'] / n:.0%} parse into valid layouts"
                                              + (f"; rejected: {summary}" if summary else ""))
    fig.suptitle(head, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


__all__ = ["dream_grid_figure"]
