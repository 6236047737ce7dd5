"""benchmarks/run_all.py writes BENCHMARKS.md: a section measured again keeps the notes written below
its table, a section not measured stays as it was, hand-written sections follow."""

OLD = """# Benchmarks

old header

## Drone world (ActiveShooting-v0)

| size | ratio |
| 84 | 0.90 |

_Section took 130 s._

Written by hand: the ratio drifts by 0.08 between runs.

## Driving (issue 13)

| ratio | 3.4 |

_Section took 20 s._

## Drone active shooting (paper 002)

Written by hand from the runs below.
"""


def test_a_measured_section_keeps_its_hand_notes_and_the_others_stay(tmp_path, bench_script):
    mod = bench_script("run_all")
    path = tmp_path / "BENCHMARKS.md"
    path.write_text(OLD)
    sections = [("drone", "Drone world (issue 12)"), ("driving", "Driving (issue 13)")]
    text = mod.assemble(["# Benchmarks", "", "new header", ""], sections,
                        {"drone": ("## Drone world (ActiveShooting-v0)\n\n| size | ratio |\n| 84 | 0.93 |", 12.0)},
                        mod._sections(path))
    assert "| 84 | 0.93 |" in text and "| 84 | 0.90 |" not in text      # measured again
    assert "_Section took 12 s._\n\nWritten by hand: the ratio drifts" in text   # its notes kept below it
    assert text.count("Written by hand: the ratio drifts") == 1
    assert "| ratio | 3.4 |\n\n_Section took 20 s._" in text           # not measured: as it was
    assert text.index("## Driving") < text.index("## Drone active shooting")   # hand sections follow
    assert "Written by hand from the runs below." in text and "old header" not in text


def test_hand_notes_are_what_follows_the_took_line(bench_script):
    mod = bench_script("run_all")
    assert mod.hand_notes("## A\n\n| x |\n\n_Section took 5 s._\n\nnote\n") == "note"
    assert mod.hand_notes("## A\n\n| x |\n\n_Section took 5 s._\n") == ""
    assert mod.hand_notes("## B (by hand)\n\nno took line\n") == ""
