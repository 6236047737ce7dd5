"""The headline figures (docs/figures.yaml): what each is, its command, seeds, machine and commit, and
whether the code it was measured on has changed since.

    .venv/bin/python docs/figures.py            # lists the stale figures; exit 1 if any (make figures)
    .venv/bin/python docs/figures.py --markdown # the table the docs show

A figure is **stale** when any path it depends on (its world, task, learner, config) differs between
the commit it was measured at and the working tree (``git diff --name-only COMMIT -- PATHS``): the
figure then belongs to other code, and must be measured again (and its entry updated) or shown as
stale. A commit this clone does not have counts as stale too: nothing can say the code is the same.
A depends entry ``":(exclude)PATH"`` (git's pathspec) leaves out a file inside a listed folder whose
change cannot move the figure, e.g. the video recorder (tests/test_videos.py::test_recording_does_not_change_the_evaluation).
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator

HERE = Path(__file__).resolve().parent
FIGURES = HERE / "figures.yaml"


class Figure(BaseModel):
    model_config = ConfigDict(extra="forbid")

    id: str = Field(min_length=1)            # task.metric, e.g. illumination.in_zone_test
    task: str
    what: str                                # in words, for the table
    per_seed: dict[int, float]               # the figure per seed (headline: their mean)
    goal: str | None = None                  # e.g. ">= 0.95"
    paper: str | None = None                 # the paper's figure, as the paper states it
    digits: int = Field(3, ge=0, le=6)
    command: str                             # with SEED where the seed goes
    machine: str                             # pixelpilot.core.machine.describe() of the machine it ran on
    commit: str = Field(min_length=7)        # the commit the code was at when it was measured
    date: str
    depends: list[str] = Field(min_length=1)  # repository paths whose change makes it stale (":(exclude)P": not P)
    readme: bool = False                     # shown in the README's tasks table (as short())

    @model_validator(mode="after")
    def _seeds(self) -> "Figure":
        if len(self.per_seed) < 1:
            raise ValueError(f"{self.id}: per_seed lists no seed")
        return self

    @property
    def mean(self) -> float:
        return statistics.fmean(self.per_seed.values())

    @property
    def ci95(self) -> tuple[float, float] | None:
        """Student-t 95 % interval of the mean over seeds (None for one seed)."""
        vals = list(self.per_seed.values())
        if len(vals) < 2:
            return None
        t = {2: 12.706, 3: 4.303, 4: 3.182, 5: 2.776, 6: 2.571, 7: 2.447, 8: 2.365, 9: 2.306, 10: 2.262}
        half = t.get(len(vals), 1.96) * statistics.stdev(vals) / math.sqrt(len(vals))
        return self.mean - half, self.mean + half

    def short(self) -> str:
        """``0.970 ±0.008 (3 seeds)``: the mean and the 95 % interval's half-width, for the README's table."""
        d, ci = self.digits, self.ci95
        half = f" ±{(ci[1] - ci[0]) / 2:.{d}f}" if ci else ""
        return f"{self.mean:.{d}f}{half} ({len(self.per_seed)} seed{'s' if len(self.per_seed) > 1 else ''})"

    def headline(self) -> str:
        """``0.970 (95% CI 0.962-0.978, 3 seeds)``: the string the README and docs show."""
        d = self.digits
        ci = self.ci95
        seeds = f"{len(self.per_seed)} seed{'s' if len(self.per_seed) > 1 else ''}"
        if ci is None:
            return f"{self.mean:.{d}f} ({seeds})"
        return f"{self.mean:.{d}f} (95% CI {ci[0]:.{d}f}-{ci[1]:.{d}f}, {seeds})"


def load(path: Path = FIGURES) -> list[Figure]:
    raw = yaml.safe_load(Path(path).read_text()) or []
    figs = [Figure(**entry) for entry in raw]
    ids = [f.id for f in figs]
    dup = {i for i in ids if ids.count(i) > 1}
    if dup:
        raise ValueError(f"{path}: figure ids listed twice: {sorted(dup)}")
    return figs


def changed_paths(fig: Figure, repo: Path) -> list[str] | None:
    """The depended-on paths that differ from ``fig.commit`` in the working tree; None: unknown commit."""
    known = subprocess.run(["git", "-C", str(repo), "cat-file", "-e", f"{fig.commit}^{{commit}}"],
                           capture_output=True)
    if known.returncode != 0:
        return None
    out = subprocess.run(["git", "-C", str(repo), "diff", "--name-only", fig.commit, "--", *fig.depends],
                         capture_output=True, text=True, check=True).stdout
    untracked = subprocess.run(["git", "-C", str(repo), "ls-files", "--others", "--exclude-standard", "--",
                                *fig.depends], capture_output=True, text=True, check=True).stdout
    return sorted(set(out.split()) | set(untracked.split()))


def stale(figs: list[Figure], repo: Path) -> dict[str, str]:
    """id -> why, for every stale figure."""
    why = {}
    for f in figs:
        changed = changed_paths(f, repo)
        if changed is None:
            why[f.id] = f"measured at {f.commit}, a commit this clone does not have"
        elif changed:
            more = f" and {len(changed) - 3} more" if len(changed) > 3 else ""
            why[f.id] = f"changed since {f.commit[:10]}: {', '.join(changed[:3])}{more}"
    return why


def markdown(figs: list[Figure], why: dict[str, str]) -> str:
    """The docs' table of headline figures, stale ones marked."""
    rows = ["| task | figure | value | goal | paper | seeds | measured | status |",
            "|---|---|---|---|---|---|---|---|"]
    for f in figs:
        status = f"**stale**: {why[f.id]}" if f.id in why else "current"
        per = ", ".join(f"{s}: {v:.{f.digits}f}" for s, v in sorted(f.per_seed.items()))
        rows.append(f"| {f.task} | {f.what} | {f.headline()} | {f.goal or ''} | {f.paper or ''} | {per} | "
                    f"{f.date}, `{f.commit[:10]}` | {status} |")
    commands = [f"- `{f.id}`: `{f.command}` on {f.machine}" for f in figs]
    return "\n".join(rows + ["", "Commands (SEED: each seed of the row):", "", *commands]) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", action="store_true", help="print the table the docs show")
    ap.add_argument("--file", type=Path, default=FIGURES)
    ap.add_argument("--repo", type=Path, default=HERE.parent)
    args = ap.parse_args(argv)
    try:
        figs = load(args.file)
    except (OSError, yaml.YAMLError, ValueError) as exc:   # pydantic's ValidationError is a ValueError
        print(f"error: {args.file}: {str(exc).splitlines()[0]}; fix the entry", file=sys.stderr)
        return 2
    why = stale(figs, args.repo)
    if args.markdown:
        print(markdown(figs, why), end="")
        return 0
    for fid, reason in why.items():
        print(f"stale: {fid}: {reason}")
    print(f"stale headline figures: {len(why)} of {len(figs)}")
    return 1 if why else 0


if __name__ == "__main__":
    sys.exit(main())
