"""benchmarks/run_all.py writes BENCHMARKS.md and nothing else goes there: a section measured again
is replaced, a section not measured stays as it was, and text written by hand (a section run_all does
not write, notes below a `_Section took` line) is refused before anything is measured, naming where
it belongs (docs/experiments/). The committed BENCHMARKS.md passes that check."""

from pathlib import Path

OLD = """# Benchmarks

old header

## Drone world (ActiveShooting-v0)

| size | ratio |
| 84 | 0.90 |

_Section took 130 s._

## Driving (issue 13)

| ratio | 3.4 |

_Section took 20 s._
"""

ROOT = Path(__file__).resolve().parent.parent
FIX = "move it to docs/experiments/<world>.md (BENCHMARKS.md holds only what make bench writes)"


def test_a_measured_section_is_replaced_and_the_others_stay(tmp_path, bench_script):
    mod = bench_script("run_all")
    path = tmp_path / "BENCHMARKS.md"
    path.write_text(OLD)
    sections = [("drone", "Drone world (issue 12)"), ("driving", "Driving (issue 13)")]
    previous = mod._sections(path)
    assert mod.hand_written(previous, sections) == []
    text = mod.assemble(["# Benchmarks", "", "new header", ""], sections,
                        {"drone": ("## Drone world (ActiveShooting-v0)\n\n| size | ratio |\n| 84 | 0.93 |",
                                   12.0)},
                        previous)
    assert text == ("# Benchmarks\n\nnew header\n\n## Drone world (ActiveShooting-v0)\n\n| size | ratio |\n"
                    "| 84 | 0.93 |\n\n_Section took 12 s._\n\n## Driving (issue 13)\n\n| ratio | 3.4 |\n\n"
                    "_Section took 20 s._\n")


def test_hand_written_text_is_refused_naming_the_section(tmp_path, bench_script):
    mod = bench_script("run_all")
    path = tmp_path / "BENCHMARKS.md"
    took = "_Section took 130 s._\n"
    path.write_text(OLD.replace(took, took + "\nWritten by hand: it drifts.\n")
                    + "\n## Drone active shooting (paper 002)\n\nA story.\n")
    problems = mod.hand_written(mod._sections(path), [("drone", "Drone world (issue 12)"),
                                                      ("driving", "Driving (issue 13)")])
    assert problems == [
        "section 'Drone active shooting' is not one make bench writes; " + FIX,
        "section 'Drone world' has text below its '_Section took' line; " + FIX,
    ]


def test_hand_notes_are_what_follows_the_took_line(bench_script):
    mod = bench_script("run_all")
    assert mod.hand_notes("## A\n\n| x |\n\n_Section took 5 s._\n\nnote\n") == "note"
    assert mod.hand_notes("## A\n\n| x |\n\n_Section took 5 s._\n") == ""
    assert mod.hand_notes("## B (by hand)\n\nno took line\n") == ""


def test_the_committed_benchmarks_is_what_make_bench_writes(bench_script):
    mod = bench_script("run_all")
    path = ROOT / "BENCHMARKS.md"
    assert mod.hand_written(mod._sections(path), mod.SECTIONS) == []
    assert len(path.read_text().splitlines()) <= 600
