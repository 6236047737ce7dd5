"""Figures that know their code (issue 40): docs/figures.yaml and its stale check (docs/figures.py)."""

import importlib.util
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _figures_module():
    spec = importlib.util.spec_from_file_location("figures", ROOT / "docs" / "figures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


figures = _figures_module()


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, check=True).stdout.strip()


def _scratch(tmp_path: Path) -> tuple[Path, str]:
    repo = tmp_path / "repo"
    (repo / "src" / "world").mkdir(parents=True)
    (repo / "src" / "world" / "env.py").write_text("STEP = 1\n")
    (repo / "src" / "other.py").write_text("X = 1\n")
    _git(repo.parent, "init", "-q", str(repo))
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "add", ".")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "measured here")
    return repo, _git(repo, "rev-parse", "HEAD")


def _figure(commit: str, **over) -> "figures.Figure":
    data = dict(id="world.score", task="world", what="score", per_seed={0: 0.9, 1: 0.95, 2: 1.0},
                command="pixelpilot run world --set train.seed=SEED", machine="m", commit=commit,
                date="2026-12-24", depends=["src/world"])
    return figures.Figure(**{**data, **over})


def test_a_figure_is_stale_once_its_code_changes_in_a_commit(tmp_path):
    repo, commit = _scratch(tmp_path)
    fig = _figure(commit)
    assert figures.stale([fig], repo) == {}
    (repo / "src" / "other.py").write_text("X = 2\n")          # a path it does not depend on
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qam", "elsewhere")
    assert figures.stale([fig], repo) == {}
    (repo / "src" / "world" / "env.py").write_text("STEP = 2\n")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qam", "the world changes")
    why = figures.stale([fig], repo)
    assert list(why) == ["world.score"] and "src/world/env.py" in why["world.score"]


def test_uncommitted_and_new_files_make_it_stale_and_a_revert_does_not(tmp_path):
    repo, commit = _scratch(tmp_path)
    fig = _figure(commit)
    (repo / "src" / "world" / "env.py").write_text("STEP = 3\n")
    assert "src/world/env.py" in figures.stale([fig], repo)["world.score"]
    (repo / "src" / "world" / "env.py").write_text("STEP = 1\n")     # back as it was measured
    assert figures.stale([fig], repo) == {}
    (repo / "src" / "world" / "new.py").write_text("Y = 1\n")
    assert "src/world/new.py" in figures.stale([fig], repo)["world.score"]


def test_an_unknown_commit_is_stale(tmp_path):
    repo, _ = _scratch(tmp_path)
    why = figures.stale([_figure("0123456789abcdef0123456789abcdef01234567")], repo)
    assert "does not have" in why["world.score"]


def test_headline_is_the_mean_over_seeds_with_a_t_interval():
    fig = _figure("abcdef1")
    # mean 0.95, sd 0.05, t(2) 4.303: half-width 4.303 * 0.05 / sqrt(3) = 0.1242
    assert fig.headline() == "0.950 (95% CI 0.826-1.074, 3 seeds)"
    assert _figure("abcdef1", per_seed={0: 0.5}).headline() == "0.500 (1 seed)"
    assert fig.short() == "0.950 ±0.124 (3 seeds)" and _figure("abcdef1", per_seed={0: 0.5}).short() == "0.500 (1 seed)"


def test_the_check_prints_its_count_and_fails_on_a_stale_figure(tmp_path, capsys):
    repo, commit = _scratch(tmp_path)
    path = tmp_path / "figures.yaml"
    path.write_text(f"- {{id: world.score, task: world, what: score, per_seed: {{0: 1.0}}, command: c, machine: m, "
                    f"commit: {commit}, date: d, depends: [src/world]}}\n")
    assert figures.main(["--file", str(path), "--repo", str(repo)]) == 0
    assert capsys.readouterr().out.strip().endswith("stale headline figures: 0 of 1")
    (repo / "src" / "world" / "env.py").write_text("STEP = 9\n")
    assert figures.main(["--file", str(path), "--repo", str(repo)]) == 1
    assert "stale headline figures: 1 of 1" in capsys.readouterr().out


def test_duplicate_ids_are_refused(tmp_path):
    path = tmp_path / "f.yaml"
    entry = "{id: a, task: t, what: w, per_seed: {0: 1.0}, command: c, machine: m, commit: abcdef1, date: d, depends: [x]}"
    path.write_text(f"- {entry}\n- {entry}\n")
    with pytest.raises(ValueError, match="listed twice"):
        figures.load(path)
def test_the_shipped_figures_load_and_depend_on_paths_that_exist():
    figs = figures.load()
    assert figs, "docs/figures.yaml lists no headline figure"
    for f in figs:
        for p in f.depends:
            p = p.removeprefix(":(exclude)")
            assert (ROOT / p).exists(), f"{f.id}: depends on {p}, which is not in the repository"
        assert len(f.per_seed) >= 3, f"{f.id}: a headline figure is a mean over 3 seeds or more"




PQN_ONLY = ("src/pixelpilot/agents/pqn.py", "src/pixelpilot/training/pqn.py", "src/pixelpilot/training/device_rollout.py")


def test_a_figure_leaves_out_pqns_modules_only_where_its_config_trains_a_dqn():
    """Leaving PQN's modules out of a figure's depends is true only of a DQN's figure: the config it
    depends on must train with agent.algo dqn (else the exclusion would hide a change to its learner)."""
    from pixelpilot.config import load_config

    for f in figures.load():
        left_out = {p.removeprefix(":(exclude)") for p in f.depends if p.startswith(":(exclude)")}
        if not left_out & set(PQN_ONLY):
            continue
        configs = [p for p in f.depends if p.startswith("configs/") and p.endswith(".yaml")]
        assert configs, f"{f.id}: leaves PQN's modules out but depends on no config to show it trains a DQN"
        for c in configs:
            assert load_config(ROOT / c).agent.algo == "dqn", f"{f.id}: {c} trains PQN, whose modules it leaves out"


def test_the_readme_tasks_table_shows_the_recorded_figures():
    """The README's row of a task shows its headline figure as docs/figures.yaml records it (so a figure
    measured again cannot be left behind in the README)."""
    rows = {}
    for line in (ROOT / "README.md").read_text().splitlines():
        m = re.match(r"\| \[([\w-]+)\]", line)
        if m:
            rows[m.group(1)] = line
    shown = [f for f in figures.load() if f.readme]
    assert shown, "no figure of docs/figures.yaml is marked readme: true"
    for f in shown:
        assert f.task in rows, f"README's tasks table has no row for {f.task}"
        assert f.short() in rows[f.task], f"README's {f.task} row does not show {f.id} as {f.short()!r}"
