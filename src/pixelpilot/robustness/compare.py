"""Vanilla vs defended agents on the same attack grid: one table a person reads at a glance.

``compare_grids(vanilla, {name: defended, ...})`` takes the metrics dicts of ``run_attack_grid``
(same attacks, episodes and seeds; refused otherwise) and says, per attack, how much of its own
clean return each agent keeps and whether a defended agent meets issue 5's goal (keeps >= 80 % of
its clean return under the attack) or by how many points it misses it. "Kept" is relative to the
agent's *own* clean return, as the goal is stated; the clean row shows what a defense costs
without any attack, and "vs vanilla clean" what the defended agent under attack keeps of the
undefended agent's clean return (a defense that lowers the clean return cannot hide behind it).
"""

from __future__ import annotations

import math
import shutil
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import read_json
from pixelpilot.robustness.grid import AttackGrid, run_attack_grid
from pixelpilot.runs import load_counters
from pixelpilot.runs.checkpoints import config_identity, saved_config
from pixelpilot.runs.folder import is_run

GOAL = 0.8  # issue 5: a defended agent keeps at least 80 % of its clean score under the same attack


def _kept(m: dict, clean: dict) -> float | None:
    base = clean["mean_return"]
    return m["mean_return"] / base if base > 0 else None


def compare_grids(
    vanilla: dict, defended: dict[str, dict], goal: float = GOAL, train_s: dict[str, float | None] | None = None
) -> dict:
    """The comparison of each defended grid against the vanilla one (pure: dicts in, dict out)."""
    for name, d in defended.items():
        if d["seeds"] != vanilla["seeds"] or set(d["attacks"]) != set(vanilla["attacks"]):
            raise PixelpilotError(
                f"compare {name}: its grid ({len(d['attacks'])} attacks, seeds {d['seeds'][0]}..) differs "
                f"from the vanilla grid ({len(vanilla['attacks'])} attacks, seeds {vanilla['seeds'][0]}..); "
                "run both with the same --attack, --episodes and --seed"
            )
    task = vanilla.get("task_metric")
    v_clean = vanilla["clean"]
    rows: list[dict[str, Any]] = []
    for attack in ["clean", *vanilla["ranking"]]:
        v = v_clean if attack == "clean" else vanilla["attacks"][attack]
        row: dict[str, Any] = {
            "attack": attack,
            "vanilla": {"mean_return": v["mean_return"], "kept": _kept(v, v_clean), task: v.get(task)}
            if task else {"mean_return": v["mean_return"], "kept": _kept(v, v_clean)},
            "defended": {},
        }
        for name, d in defended.items():
            dm = d["clean"] if attack == "clean" else d["attacks"][attack]
            kept = _kept(dm, d["clean"])
            cell = {
                "mean_return": dm["mean_return"],
                "kept": kept,
                "vs_vanilla_clean": _kept(dm, v_clean),
                "goal_met": None if kept is None else bool(kept >= goal),
                "gap_points": None if kept is None else max(0.0, 100 * (goal - kept)),
            }
            if task:
                cell[task] = dm.get(task)
            row["defended"][name] = cell
        rows.append(row)
    attacked = [r for r in rows if r["attack"] != "clean"]
    summary = {}
    for name in defended:
        cells = [r["defended"][name] for r in attacked]
        known = [c for c in cells if c["goal_met"] is not None]
        summary[name] = {
            "goal_met": sum(c["goal_met"] for c in known),
            "attacks": len(cells),
            "undefined": len(cells) - len(known),
            "misses": [r["attack"] for r in attacked if r["defended"][name]["goal_met"] is False],
        }
    return {
        "goal": goal,
        "task_metric": task,
        "episodes": vanilla["episodes"],
        "seeds": vanilla["seeds"],
        "vanilla_run": vanilla.get("run"),
        "defended_runs": {k: d.get("run") for k, d in defended.items()},
        "train_s": train_s or {},
        "rows": rows,
        "summary": summary,
    }


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def render_comparison(c: dict) -> str:
    """Markdown: one row per attack, per defended agent its return, % of its clean kept and the goal."""
    names = list(c["defended_runs"])
    goal = f"{100 * c['goal']:.0f} %"
    lines = [
        "# Vanilla vs defended under attack",
        "",
        f"Vanilla: `{c['vanilla_run']}`; "
        + "; ".join(f"{n}: `{r}`" for n, r in c["defended_runs"].items())
        + f". {c['episodes']} episodes per attack, seeds {c['seeds'][0]}..{c['seeds'][-1]}, the same for all.",
        (
            "'kept' = return under the attack / the same agent's clean return. Goal: a defended agent keeps "
            f">= {goal} (a miss shows the gap in percentage points)."
        ),
        "",
    ]
    head = "| attack | vanilla | kept |" + "".join(f" {n} | kept | goal |" for n in names)
    lines += [head, "|---" * (3 + 3 * len(names)) + "|"]
    for r in c["rows"]:
        v = r["vanilla"]
        cells = f"| `{r['attack']}` | {_num(v['mean_return'])} | {_pct(v['kept'])} |"
        for n in names:
            d = r["defended"][n]
            if r["attack"] == "clean":
                verdict = f"{_pct(d['vs_vanilla_clean'])} of vanilla"
            elif d["goal_met"] is None:
                verdict = "- (clean <= 0)"
            else:
                verdict = "met" if d["goal_met"] else f"**miss by {d['gap_points']:.0f} pts**"
            cells += f" {_num(d['mean_return'])} | {_pct(d['kept'])} | {verdict} |"
        lines.append(cells)
    task = c["task_metric"]
    if task:
        lines += ["", f"{task} (clean / each attack):", ""]
        lines += ["| attack | vanilla |" + "".join(f" {n} |" for n in names), "|---" * (2 + len(names)) + "|"]
        for r in c["rows"]:
            lines.append(
                f"| `{r['attack']}` | {_num(r['vanilla'].get(task))} |"
                + "".join(f" {_num(r['defended'][n].get(task))} |" for n in names)
            )
    lines += [""]
    for n, s in c["summary"].items():
        miss = ", ".join(f"`{a}`" for a in s["misses"]) or "none"
        lines.append(f"- **{n}**: meets the {goal} goal on {s['goal_met']} of {s['attacks']} attacks; misses: {miss}.")
    t = c.get("train_s") or {}
    if t.get("vanilla"):
        lines += ["", "Training wall-clock (same config, steps and seed; from each run's last checkpoint):", ""]
        for n in ["vanilla", *names]:
            if t.get(n) is not None:
                lines.append(f"- {n}: {t[n]:.0f} s ({t[n] / t['vanilla']:.2f}x vanilla)")
    return "\n".join(lines) + "\n"


def train_seconds(run: str | Path | None) -> float | None:
    """A run's training wall-clock (its last checkpoint's counters), None where it has none."""
    if not isinstance(run, (str, Path)):
        return None
    try:

        return float(load_counters(Path(run))["wall_clock_s"])
    except (OSError, KeyError, ValueError, PixelpilotError):
        return None


@dataclass
class Baseline:
    """The vanilla side of a comparison: its grid's metrics and the grid to run on the other agent."""

    metrics: dict
    specs: list[str]
    episodes: int
    seed: int
    train_s: float | None
    staged: Path | None = None
    dest: Path | None = None

    def commit(self) -> None:
        """Move a freshly run vanilla grid into OUT/vanilla (after the defended grid succeeded)."""
        if self.staged is not None and self.dest is not None:
            if self.dest.exists():
                shutil.rmtree(self.dest)
            self.staged.rename(self.dest)
            self.staged = None


def _grid_shape_ok(m: dict) -> bool:
    """What compare_grids reads of an earlier grid: attacks and their mean returns, episodes, seeds."""
    def mean_ok(x) -> bool:
        return isinstance(x, dict) and type(x.get("mean_return")) in (int, float) and math.isfinite(x["mean_return"])

    attacks, seeds = m.get("attacks"), m.get("seeds")
    return (isinstance(attacks, dict) and all(isinstance(k, str) and mean_ok(v) for k, v in attacks.items())
            and mean_ok(m.get("clean")) and type(m.get("episodes")) is int and m["episodes"] >= 1
            and type(m.get("seed")) is int and isinstance(seeds, list) and len(seeds) >= 1
            and all(type(x) is int for x in seeds) and isinstance(m.get("ranking"), list)
            and all(isinstance(r, str) and r in attacks for r in m["ranking"])
            and isinstance(m.get("task_metric"), (str, type(None))))


def read_attack_metrics(path: Path) -> dict | None:
    """An earlier ``pixelpilot attack`` grid in ``path`` (None if the folder holds none); a metrics.json
    that claims to be one but is damaged is one error line."""
    f = path / "metrics.json"
    if not f.is_file():
        return None
    m = read_json(f, "attack metrics", "rerun pixelpilot attack on the vanilla run, or pass the run itself")
    if "attacks" not in m or "clean" not in m:
        return None
    if not _grid_shape_ok(m):
        raise PixelpilotError(f"{f}: not the metrics of a complete attack grid (attacks, clean, episodes, seeds, "
                              "ranking); rerun pixelpilot attack on the vanilla run, or pass the run itself")
    return m


def _trained_as(cfg_dict: dict) -> dict:
    """What two runs of a comparison must share: the config but its name, its training defense and its
    evaluation settings (the grid sets its own episodes and seeds)."""
    ident = config_identity(cfg_dict)
    for key in ("name", "defense", "eval"):
        ident.pop(key, None)
    ident["env"].pop("vectorization", None)  # defend retrains a torch-batch run on the same world's numpy batch
    return ident


def check_comparable(run: Path, base: str | Path) -> None:
    """``attack --compare BASE``: the vanilla side must be the same env and config as ``run`` (but its
    defense), or the comparison and its "same config" label are false. BASE is a run or an earlier
    attack's --out folder (its metrics name the run and env it attacked)."""
    base = Path(base)
    ours = saved_config(run).model_dump(mode="json")
    done = read_attack_metrics(base) if base.is_dir() and not is_run(base) else None
    if done is not None:
        if done.get("env_id") != ours["env"]["id"]:
            raise PixelpilotError(f"--compare {base}: that grid attacked {done.get('env_id')!r}, this run is "
                                  f"{ours['env']['id']!r}; compare runs of the same env")
        vanilla = Path(done["run"]) if isinstance(done.get("run"), str) else None
        if vanilla is None or not is_run(vanilla):
            return  # the vanilla run was moved: its env is all that can be checked
        base = vanilla
    theirs = saved_config(base).model_dump(mode="json")
    if _trained_as(theirs)["env"] != _trained_as(ours)["env"]:
        raise PixelpilotError(f"--compare {base}: another env ({theirs['env']['id']} with its kwargs) than {run} "
                              f"({ours['env']['id']}); compare a run with the vanilla run of the same env")
    a, b = _flat(_trained_as(theirs)), _flat(_trained_as(ours))
    diff = sorted(k for k in set(a) | set(b) if a.get(k, None) != b.get(k, None))
    if diff:
        raise PixelpilotError(f"--compare {base}: not the same config as {run} (they differ in "
                              f"{', '.join(diff[:5])}); compare a defended run with the vanilla run it was made from")


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


@contextmanager
def staged_baseline(base: str | Path, out: str | Path, grid: AttackGrid):
    """The vanilla grid for ``pixelpilot attack --compare BASE``. BASE is a run (its grid is run now
    with ``specs``/``episodes``/``seed``, staged beside OUT and moved to OUT/vanilla on commit) or
    the --out folder of an earlier ``pixelpilot attack`` on it (reused: its attacks, episodes and
    seed then define the grid). Nothing is left behind if the comparison fails."""
    base, out = Path(base), Path(out)
    specs, episodes, seed = grid.specs, grid.episodes, grid.seed
    if not base.is_dir():
        raise PixelpilotError(f"--compare {base}: no such folder; pass the vanilla run or its attack --out folder")
    done = read_attack_metrics(base)
    if done is not None:
        if (specs and set(specs) != set(done["attacks"])) or (episodes and episodes != done["episodes"]) or (
            seed is not None and seed != done["seed"]
        ):
            raise PixelpilotError(
                f"--compare {base}: that grid was run with other --attack/--episodes/--seed; drop them to "
                "reuse its grid, or pass the vanilla run folder to run yours"
            )
        yield Baseline(done, list(done["attacks"]), done["episodes"], done["seed"], train_seconds(done.get("run")))
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-vanilla-", dir=out.parent))
    try:
        m = run_attack_grid(base, grid, out=tmp / "vanilla")
        b = Baseline(m, list(m["attacks"]), m["episodes"], m["seed"], train_seconds(base),
                     staged=tmp / "vanilla", dest=out / "vanilla")
        yield b
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


__all__ = ["GOAL", "Baseline", "check_comparable", "read_attack_metrics", "compare_grids", "render_comparison", "staged_baseline", "train_seconds"]
