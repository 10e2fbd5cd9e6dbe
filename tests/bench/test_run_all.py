"""bench.run_all --merge: sections of scripts not run again are kept, in their own words."""

from __future__ import annotations

from pathlib import Path

from bench.run_all import kept_sections, write_results


def run(name: str, out: str) -> dict[str, object]:
    return {
        "name": name,
        "date": "2026-12-15 12:00 UTC",
        "commit": "abc1234",
        "command": f".venv/bin/python bench/{name}",
        "rc": 0,
        "wall_s": 1.0,
        "load_before": (0.5, 0.5, 0.5),
        "load_after": (0.5, 0.5, 0.5),
        "output": out,
        "stderr_tail": "",
        "data": [],
    }


def test_merge_keeps_the_sections_not_run_again(tmp_path: Path) -> None:
    md = tmp_path / "RESULTS.md"
    write_results(
        [run("bench_soak.py", "soak figures"), run("bench_fusion.py", "old fusion")], False, md
    )
    kept = kept_sections(md, {"bench_fusion.py"})
    assert [k[0] for k in kept] == ["bench_soak.py"]
    write_results([run("bench_fusion.py", "new fusion")], False, md, kept)
    text = md.read_text()
    assert "soak figures" in text and "new fusion" in text and "old fusion" not in text
    assert text.count("| `bench_soak.py` |") == 1 and text.count("## bench_soak.py") == 1
    assert "kept from earlier runs" in text and "at commit abc1234" in text


def test_nothing_kept_without_a_file(tmp_path: Path) -> None:
    assert kept_sections(tmp_path / "none.md", set()) == []
