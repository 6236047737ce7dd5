"""Attack benchmarks (issue 5): the default attack grid on trained illumination and navigation agents.

For each agent: the wall-clock of the full default grid (`pixelpilot attack`, goal: < 10 min on 2
cores), each attack's evaluation time against the clean evaluation's (goal: PGD-10 <= 3x, the others
< 1.2x), measured against both the lockstep clean baseline of the same grid run and the sequential
clean evaluation of `pixelpilot evaluate` (one episode after the other, batch 1), and what PGD at
4/255 costs the vanilla agent.

Training defenses (illumination): defended copies of the vanilla agent (`pixelpilot defend`, same
config, budget and seed) with PGD adversarial training and with attack augmentation, on the same
grid and seeds: % of its own clean return each keeps under every attack against the 80 % goal,
their training wall-clock against the vanilla run's, and the cost of one learner update and of
one augmented env step side by side with the plain ones.

    .venv/bin/python benchmarks/bench_attacks.py [--steps N] [--episodes N] [--only illumination]
                                                 [--run illumination=DIR ...]
                                                 [--defended adversarial=DIR ...] [--no-defenses]

``--steps`` shortens the agents' training (default: each task's default config) for a quick look;
``--run NAME=DIR`` measures an already trained run instead of training one; ``--defended
NAME=DIR`` an already defended copy of the illumination run (NAME in DEFENSES).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import torch

from pixelpilot.robustness.compare import compare_grids, render_comparison, train_seconds
from pixelpilot.robustness.grid import AttackGrid, run_attack_grid
from pixelpilot.tasks.registry import TaskOptions, get_task
from pixelpilot.tasks.runner import load_task
from pixelpilot.evaluation.evaluate import load_policy, run_episodes
from pixelpilot.training.loop import train

EPISODES = 10
# `pixelpilot defend --defense ...` of each defended copy (the defaults: PGD-3 at 4/255 on half of
# each batch; random DoS bursts; DoS and noise bursts, see pixelpilot.robustness.defenses.AUGMENT_PRESETS)
DEFENSES = {"adversarial": ["adversarial"], "augment": ["augment"], "augment_dos_noise": ["augment:dos,noise"]}


def illumination_config(out: Path, steps: int | None):
    over = [f"train.total_timesteps={steps}"] if steps else []
    return load_task(get_task("illumination"), TaskOptions(out=out, overrides=over, quiet=True)).train_cfg


def navigation_config(out: Path, steps: int | None):
    over = [f"train.total_timesteps={steps}"] if steps else []
    return load_task(get_task("navigation"), TaskOptions(out=out, overrides=over, quiet=True)).train_cfg


AGENTS = {"illumination": illumination_config, "navigation": navigation_config}


def bench_agent(name: str, root: Path, steps: int | None, episodes: int, trained: Path | None = None) -> dict:
    if trained is None:
        run = root / name
        cfg = AGENTS[name](run, steps)
        t = time.perf_counter()
        train(cfg, run, quiet=True)
        train_s = time.perf_counter() - t
    else:
        run, train_s = trained, None
    checkpoint = "best" if (run / "checkpoints" / "best" / "best.json").is_file() else "latest"
    policy = load_policy(run, checkpoint=checkpoint)
    t = time.perf_counter()
    seq = run_episodes(
        policy, policy.config, episodes, policy.config.eval.seed, policy.config.agent.eval_epsilon
    )
    sequential_s = time.perf_counter() - t
    t = time.perf_counter()
    m = run_attack_grid(run, AttackGrid(None, episodes=episodes, checkpoint=checkpoint), out=root / f"{name}-attack")
    grid_s = time.perf_counter() - t
    seq_steps = seq["mean_length"] * seq["episodes"]
    return {
        "name": name,
        "run": run,
        "train_s": train_s,
        "steps": policy.step,
        "sequential_clean_s": sequential_s,
        "sequential_clean_s_per_step": sequential_s / max(seq_steps, 1),
        "sequential_return": seq["mean_return"],
        "grid_s": grid_s,
        "metrics": m,
    }


def table(r: dict) -> list[str]:
    m = r["metrics"]
    c = m["clean"]
    task = m["task_metric"]
    trained = f"{r['train_s']:.0f} s" if r["train_s"] is not None else "trained beforehand"
    lines = [
        f"### {r['name']} ({m['checkpoint']} checkpoint at {r['steps']:,} training steps, {trained}; "
        f"{m['episodes']} episodes "
        f"of {c['mean_length']:.0f} steps per attack)",
        "",
        f"Full default grid ({len(m['attacks'])} attacks + clean): **{r['grid_s']:.0f} s** (goal < 600 s). "
        f"Clean evaluation: lockstep {c['eval_seconds']:.2f} s, sequential (`pixelpilot evaluate`) "
        f"{r['sequential_clean_s']:.2f} s.",
        "",
        f"| attack | return (clean {c['mean_return']:.3g}) | kept | {task or 'task'} | "
        "time vs lockstep clean | "
        "time vs sequential clean | goal |",
        "|---|---|---|---|---|---|---|",
    ]
    for t in m["ranking"]:
        a = m["attacks"][t]
        goal = "<= 3x" if a["kind"] == "pgd" else ("-" if a["kind"] in ("fgsm", "transfer") else "< 1.2x")
        kept = "-" if a["return_retained"] is None else f"{100 * a['return_retained']:.0f} %"
        lines.append(
            f"| `{t}` | {a['mean_return']:.3g} | {kept} | {a.get(task, float('nan')):.3g} | "
            f"{a['time_ratio_vs_clean']:.2f}x | "
            f"{a['seconds_per_step'] / r['sequential_clean_s_per_step']:.2f}x | {goal} |"
        )
    pgd = [a for a in m["attacks"].values() if a["kind"] == "pgd"]
    if pgd:
        p = pgd[0]
        kept = "-" if p["return_retained"] is None else f"{100 * p['return_retained']:.0f} %"
        lines += [
            "",
            f"PGD-10 at 4/255 on the vanilla agent: return {c['mean_return']:.3g} -> {p['mean_return']:.3g} "
            f"({kept} kept)"
            + (f", {task} {c.get(task, float('nan')):.3g} -> {p.get(task, float('nan')):.3g}" if task else "")
            + ".",
        ]
    return lines


def update_and_step_costs(cfg, repeats: int = 300) -> dict:
    """ms per learner update (batch as configured) plain vs PGD adversarial training (the default
    AdversarialTrainingConfig), and us per vector env step plain vs under DoS + noise augmentation;
    interleaved side by side in this process, medians of 5 rounds."""
    import numpy as np

    from pixelpilot.agents.dqn import DQNLearner
    from pixelpilot.robustness.defenses import (AUGMENT_PRESETS, AdversarialBatches, AdversarialTrainingConfig,
                                                augment_training_env)
    from pixelpilot.replay.buffer import Batch
    from pixelpilot.envs.make import make_vector_env

    envs = make_vector_env(cfg.env)
    space, act = envs.single_observation_space, envs.single_action_space
    adv_cfg = AdversarialTrainingConfig()
    learner = DQNLearner(space, act, cfg.agent, cfg.network, "cpu")
    transform = AdversarialBatches(adv_cfg, seed=0)
    rng = np.random.default_rng(0)
    b = cfg.agent.batch_size
    obs = rng.integers(0, 256, (b, *space.shape), dtype=np.uint8)
    batch = Batch(obs, rng.integers(0, act.n, b), rng.random(b).astype(np.float32),
                  np.full(b, 0.95, np.float32), obs[::-1].copy(), np.ones(b, np.float32), np.arange(b))
    aug = augment_training_env(make_vector_env(cfg.env), [AUGMENT_PRESETS[n] for n in ("dos", "noise")])
    actions = rng.integers(0, act.n, (repeats, envs.num_envs))

    def updates(adv: bool) -> float:
        t = time.perf_counter()
        for _ in range(repeats // 3):
            learner.update(batch, transform=transform if adv else None)
        return (time.perf_counter() - t) / (repeats // 3) * 1e3

    def steps(e) -> float:
        e.reset(seed=0)
        t = time.perf_counter()
        for a in actions:
            e.step(a)
        return (time.perf_counter() - t) / repeats * 1e6

    rounds = {"plain": [], "adversarial": [], "env": [], "augmented": []}
    try:
        updates(False), updates(True)  # warm-up
        for _ in range(5):
            rounds["plain"].append(updates(False))
            rounds["adversarial"].append(updates(True))
            rounds["env"].append(steps(envs))
            rounds["augmented"].append(steps(aug))
    finally:
        envs.close()
        aug.close()
    med = {k: float(np.median(v)) for k, v in rounds.items()}
    return {**med, "adv_cfg": adv_cfg, "batch": b, "num_envs": cfg.env.num_envs}


def bench_defenses(r: dict, root: Path, episodes: int, trained: dict[str, Path] | None = None) -> list[str]:
    """Defended copies of the vanilla run ``r`` (trained now, or given), on the vanilla grid."""
    from pixelpilot.runs.checkpoints import saved_config
    from pixelpilot.tasks.commands import defend_command as defend

    vanilla = r["metrics"]
    grids, train_s, defense = {}, {"vanilla": r["train_s"] or train_seconds(r["run"])}, {}
    for name, specs in DEFENSES.items():
        run = (trained or {}).get(name)
        if run is None:
            run = root / f"{r['name']}-{name}"
            defend(r["run"], specs, run, quiet=True)
        train_s[name] = train_seconds(run)
        defense[name] = saved_config(run).defense
        grids[name] = run_attack_grid(run, AttackGrid(list(vanilla["attacks"]), episodes=vanilla["episodes"],
                                                      seed=vanilla["seed"], checkpoint=vanilla["checkpoint"]))
    c = compare_grids(vanilla, grids, train_s=train_s)
    cost = update_and_step_costs(load_policy(r["run"]).config)
    a = defense["adversarial"].adversarial
    from pixelpilot.runs import load_counters

    counters = load_counters(Path(r["run"]))
    updates, vsteps = counters["updates"], counters["vector_steps"]
    body = render_comparison(c).split("\n", 2)[2]  # without its title: this is a subsection
    return [
        f"### Training defenses on the {r['name']} agent (`pixelpilot defend`, same config, steps and seed)",
        "",
        (
            f"- `adversarial`: PGD-{a.steps} at eps {a.eps} (random start, alpha 2.5*eps/steps) replacing "
            f"{a.fraction:.0%} of every batch's observations, TD targets on the clean next observations."
        ),
        *(
            f"- `{n}`: the training envs under " + ", ".join(f"`{x}`" for x in defense[n].augment)
            + "; replay stores the attacked readings."
            for n in defense
            if defense[n].augment
        ),
        "",
        body.rstrip(),
        "",
        (
            f"Cost side by side (this process, medians of 5 rounds): one learner update (batch {cost['batch']}) "
            f"{cost['plain']:.2f} ms plain, {cost['adversarial']:.2f} ms with adversarial training "
            f"(**{cost['adversarial'] / cost['plain']:.2f}x**); one vector env step ({cost['num_envs']} envs) "
            f"{cost['env']:.0f} us plain, {cost['augmented']:.0f} us under DoS + noise bursts "
            f"(**{cost['augmented'] / cost['env']:.2f}x**)."
        ),
        "",
        (
            "The wall-clocks above come from runs trained one after the other on a machine shared with "
            "other work, so they carry its load; the side-by-side costs say what each defense adds: "
            f"{updates:,} updates x {cost['adversarial'] - cost['plain']:.2f} ms = "
            f"**{updates * (cost['adversarial'] - cost['plain']) / 1e3:.0f} s** for adversarial training, "
            f"{vsteps:,} vector steps x {cost['augmented'] - cost['env']:.0f} us = "
            f"**{vsteps * (cost['augmented'] - cost['env']) / 1e6:.0f} s** for augmentation, on top of the "
            f"vanilla run's {train_s['vanilla']:.0f} s."
        ),
    ]


def main(
    steps: int | None = None,
    episodes: int = EPISODES,
    only: list[str] | None = None,
    runs: dict[str, Path] | None = None,
    defenses: bool = True,
    defended: dict[str, Path] | None = None,
) -> str:
    torch.set_num_threads(1)
    lines = [
        "Command: `.venv/bin/python benchmarks/bench_attacks.py"
        + (f" --steps {steps}" if steps else "")
        + "".join(f" --run {k}=..." for k in (runs or {}))
        + "".join(f" --defended {k}=..." for k in (defended or {}))
        + ("" if defenses else " --no-defenses")
        + f" --episodes {episodes}`; machine: {os.cpu_count()} CPU cores, torch threads 1.",
        "",
        "Ratios: each attack's evaluation time per agent step over the clean one's, same episodes and seeds; "
        "'lockstep' is the clean run of the same grid (all episodes in one batch), 'sequential' is "
        "`pixelpilot evaluate` (one episode after another). Gradient attacks cost at least "
        "1 + steps x (forward + backward) network passes per decision, so their ratio against a "
        "clean run whose time is mostly the network's cannot reach 3x; against the sequential "
        "evaluation the lockstep batch pays for them.",
        "",
    ]
    with tempfile.TemporaryDirectory(prefix="bench-attacks-") as tmp:
        for name in AGENTS:
            if only and name not in only:
                continue
            try:
                r = bench_agent(name, Path(tmp), steps, episodes, (runs or {}).get(name))
            except Exception as exc:  # a task still being built must not stop the other benchmarks
                lines += [
                    f"### {name}",
                    "",
                    f"not measured: {type(exc).__name__}: {str(exc).splitlines()[0]}",
                    "",
                ]
                continue
            lines += table(r) + [""]
            print("\n".join(table(r)), flush=True)
            if defenses and name == "illumination":
                try:
                    d = bench_defenses(r, Path(tmp), episodes, defended)
                except Exception as exc:  # noqa: BLE001 - report it, keep the other sections
                    d = ["### Training defenses", "", f"not measured: {type(exc).__name__}: {exc}".splitlines()[0]]
                lines += d + [""]
                print("\n".join(d), flush=True)
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, help="training steps per agent (default: the task's config)")
    ap.add_argument("--episodes", type=int, default=EPISODES)
    ap.add_argument("--only", nargs="+", choices=list(AGENTS))
    ap.add_argument("--run", action="append", default=[], metavar="NAME=DIR", help="use a trained run")
    ap.add_argument("--defended", action="append", default=[], metavar="NAME=DIR",
                    help=f"use a defended copy of the illumination run ({', '.join(DEFENSES)})")
    ap.add_argument("--no-defenses", action="store_true", help="skip the training defenses")
    a = ap.parse_args()
    runs = {k: Path(v) for k, _, v in (r.partition("=") for r in a.run)}
    defended = {k: Path(v) for k, _, v in (r.partition("=") for r in a.defended)}
    text = main(a.steps, a.episodes, a.only, runs, not a.no_defenses, defended)
    print(text)
    sys.exit(0)
