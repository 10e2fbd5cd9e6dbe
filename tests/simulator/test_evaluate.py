"""evaluate(): the paper's tables from estimates against truth, report files, figures, CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from service.cli import main as feednav
from simulator.monte_carlo_summary import monte_carlo_markdown, monte_carlo_summary
from simulator.report import BODIES, KEYS, PAPER

BIAS = np.array([0.002, -0.001, 0.0005, 0.01, -0.02, 0.03])  # m, m, m, deg, deg, deg
NOISE = np.array([0.003, 0.002, 0.004, 0.01, 0.02, 0.005])


def _fake_estimates(run: Path, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for body in ("cabin", "stewart"):
        d = np.loadtxt(run / f"truth_{body}.csv", delimiter=",", skiprows=1)[::2]
        d[:, 1:] += BIAS + rng.standard_normal((d.shape[0], 6)) * NOISE
        d[:, 4] = (d[:, 4] + 180.0) % 360.0 - 180.0
        np.savetxt(
            run / f"est_{body}.csv",
            d,
            delimiter=",",
            header="t,x,y,z,yaw,pitch,roll",
            comments="",
            fmt="%.9f",
        )


@pytest.fixture(scope="module")
def run(short_path: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("run")
    assert (
        feednav(["simulate", "--scenario", short_path, "--out", str(d), "--seed", "2", "--quiet"])
        == 0
    )
    _fake_estimates(d)
    return d


def test_report_json_has_the_issue_structure_and_right_numbers(
    run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert feednav(["evaluate", str(run), "--quiet"]) == 0
    out = capsys.readouterr().out
    rep = json.loads((run / "report.json").read_text())
    assert set(rep) == {"cabin", "stewart"}
    scale = np.array([1e3, 1e3, 1e3, 1, 1, 1])
    for body in ("cabin", "stewart"):
        assert set(rep[body]) == {"changing", "tracking"}
        for ph in ("changing", "tracking"):
            st = rep[body][ph]
            assert list(st["ave"]) == list(KEYS) and list(st["rms"]) == list(KEYS)
            ave = np.array([st["ave"][k] for k in KEYS])
            rms = np.array([st["rms"][k] for k in KEYS])
            np.testing.assert_allclose(ave, BIAS * scale, atol=4 * NOISE.max() * 1e3 / 10)
            np.testing.assert_allclose(rms, NOISE * scale, rtol=0.12)
    md = (run / "report.md").read_text()
    assert md in out
    assert "| paper RMS | 5.58 | 4.05 | 5.62 | 0.018 | 0.095 | 0.095 |" in md
    assert "| requirement (RMS) | 15 | 15 | 15 | 0.1 | 0.1 | 0.1 |" in md
    assert "| requirement (RMS) | 3 | 3 | 3 | 0.1 | 0.1 | 0.1 |" in md
    assert "**meets**" in md  # cabin: 4 mm noise is within 15 mm
    assert "**misses**" in md  # Stewart: 4 mm noise is not within 3 mm
    figs = sorted(p.name for p in run.glob("fig*.png"))
    assert len(figs) == 9 and figs[0].startswith("fig04") and figs[-1].startswith("fig12")
    assert all((run / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in figs)


def test_evaluate_needs_the_estimates(tmp_path: Path, run: Path) -> None:
    for name in ("scenario.json", "truth_cabin.csv", "truth_stewart.csv", "source.csv"):
        (tmp_path / name).write_bytes((run / name).read_bytes())
    assert feednav(["evaluate", str(tmp_path), "--quiet", "--no-figures"]) == 1


def test_monte_carlo_summary_spread() -> None:
    reps = []
    for k in range(5):
        reps.append(
            {
                b: {
                    "tracking": {
                        s: {key: float(k) for key in KEYS} for s in ("ave", "rms", "rms_total")
                    }
                }
                for b in ("cabin", "stewart")
            }
        )
    s = monte_carlo_summary(reps)
    assert s["runs"] == 5
    cell = s["cabin"]["tracking"]["rms"]["x_mm"]
    assert cell["mean"] == 2.0 and cell["min"] == 0.0 and cell["max"] == 4.0
    assert cell["std"] == pytest.approx(np.std([0, 1, 2, 3, 4]))
    # run k has every axis at k mm and k degrees: only run 0 meets 3 mm / 0.1 degrees
    verdicts = [r["stewart.tracking"]["rms"]["meets"] for r in s["per_run"]]
    assert verdicts == [True, False, False, False, False]
    assert s["per_run"][3]["cabin.tracking"]["rms_total"]["mm"] == 3.0


def test_monte_carlo_markdown_counts_the_runs_that_meet() -> None:
    def rep(z_mm: float) -> dict[str, Any]:
        st = {key: 0.001 if key.endswith("_deg") else 1.0 for key in KEYS}
        st["z_mm"] = z_mm
        return {b: {"tracking": {s: dict(st) for s in ("ave", "rms", "rms_total")}} for b in BODIES}

    s = monte_carlo_summary([rep(2.0), rep(3.5), rep(2.9)], seeds=[7, 8, 9])
    md = monte_carlo_markdown(s, "fog", [7, 8, 9])
    assert "stewart.tracking: meets in 2 of 3 runs" in md
    assert "cabin.tracking: meets in 3 of 3 runs" in md
    assert "| 8 | " in md and "3.50 ✗" in md


def test_paper_tables_are_the_papers() -> None:
    assert PAPER["cabin"]["changing"]["rms"]["x_mm"] == 14.56
    assert PAPER["stewart"]["changing"]["rms"]["z_mm"] == 2.99
    assert PAPER["stewart"]["tracking"]["rms"]["roll_deg"] == 0.093


def test_plan_reference_adds_the_stewart_control_error(run: Path) -> None:
    from simulator.evaluate import evaluate

    truth_rep = evaluate(run, figures=False)
    plan_rep = evaluate(run, figures=False, reference="plan")
    assert (run / "report_plan.json").exists() and (run / "report_plan.md").exists()
    a = truth_rep["stewart"]["tracking"]["rms"]["x_mm"]
    b = plan_rep["stewart"]["tracking"]["rms"]["x_mm"]
    # the control error (1.5 mm) adds in quadrature to the 3 mm estimate noise
    assert b > a and b == pytest.approx(np.hypot(a, 1.5), rel=0.4)
    with pytest.raises(ValueError):
        evaluate(run, figures=False, reference="nonsense")


def test_simulate_cli_list_and_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert feednav(["simulate", "--list"]) == 0
    assert "paper" in capsys.readouterr().out.split()
    assert feednav(["simulate", "--scenario", "paper"]) == 2  # no --out
    assert feednav(["simulate", "--scenario", "nope", "--out", str(tmp_path), "--quiet"]) == 1


def test_report_gives_the_published_modes(run: Path) -> None:
    from simulator.evaluate import evaluate

    meta = json.loads((run / "scenario.json").read_text())
    track = next(p for p in meta["phases"] if p["name"] == "tracking")
    t = np.linspace(track["start"], track["end"] - 1e-3, 8)
    modes = ["ts_ins"] * 6 + ["kinematic"] * 2
    lines = [
        json.dumps({"body": "stewart", "t": float(x), "mode": m})
        for x, m in zip(t, modes, strict=True)
    ]
    (run / "published.jsonl").write_text("\n".join([*lines, "not json"]) + "\n")
    try:
        evaluate(run, figures=False)
        md = (run / "report.md").read_text()
        assert "Published modes: kinematic 25.0 %, ts_ins 75.0 %" in md
    finally:
        (run / "published.jsonl").unlink()


# ------------------------------------------------------------------ published σ and modes

DT = 0.02
PH = {"align": (0.0, 10.0), "changing": (10.0, 40.0), "tracking": (40.0, 100.0)}
SIG = np.array([1e-3, 1.2e-3, 1e-3, 0.02, 0.01, 0.01])  # m, m, m, deg, deg, deg
MM_DEG = np.array([1e3, 1e3, 1e3, 1.0, 1.0, 1.0])


def _synthetic_run(d: Path, seven_columns: bool = False) -> dict[str, Any]:
    """Truth and estimates with a known error: +-2 sigma alternating on every axis (RMS/σ
    2), 4 sigma on X over 1 s of tracking (outside 3σ, and the Stewart's 3 mm), a 5 s gap
    and 2 s of ``invalid`` 100 mm off in tracking (neither counts); yaw crosses +-180."""
    t = np.round(np.arange(0.0, 100.0, DT), 9)
    n = t.size
    truth = np.zeros((n, 6))
    truth[:, 0] = 10.0 + 0.01 * t
    truth[:, 1] = -20.0
    truth[:, 2] = -150.0 - 0.001 * t
    truth[:, 3] = (179.0 + 0.02 * t + 180.0) % 360.0 - 180.0  # crosses +180 at t = 50 s
    truth[:, 4] = 0.5
    truth[:, 5] = -0.3
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    err = 2.0 * SIG * sign[:, None]
    spike = (t >= 80.0) & (t < 81.0 - 1e-9)  # 50 estimates
    err[spike, 0] = 4.0 * SIG[0] * sign[spike]
    mode = np.where(t < 10.0, "aligning", "gnss_ins").astype(object)
    bad = (t >= 70.0) & (t < 72.0 - 1e-9)  # 100 estimates
    mode[bad] = "invalid"
    err[bad, :3] = 0.1
    est = truth + err
    est[:, 3] = (est[:, 3] + 180.0) % 360.0 - 180.0
    keep = ~((t >= 60.0) & (t < 65.0 - 1e-9))  # a 5 s gap: 250 estimates
    for body in BODIES:
        np.savetxt(
            d / f"truth_{body}.csv",
            np.column_stack([t, truth]),
            delimiter=",",
            header="t,x,y,z,yaw,pitch,roll",
            comments="",
            fmt="%.10f",
        )
        with (d / f"est_{body}.csv").open("w") as f:
            if seven_columns:
                f.write("t,x,y,z,yaw,pitch,roll\n")
            else:
                f.write("t,x,y,z,yaw,pitch,roll,sx,sy,sz,syaw,spitch,sroll,mode\n")
            for i in np.flatnonzero(keep):
                row = [repr(float(v)) for v in (t[i], *est[i])]
                if not seven_columns:
                    row += [*map(repr, SIG.tolist()), str(mode[i])]
                f.write(",".join(row) + "\n")
    meta = {
        "name": "synthetic",
        "seed": 0,
        "description": "known errors",
        "phases": [{"name": k, "start": a, "end": b} for k, (a, b) in PH.items()],
    }
    (d / "scenario.json").write_text(json.dumps(meta))
    return meta


def test_rms_over_sigma_and_the_seconds_outside(tmp_path: Path) -> None:
    from simulator.evaluate import evaluate

    _synthetic_run(tmp_path)
    rep = evaluate(tmp_path, figures=False)
    assert set(rep["cabin"]) == {"changing", "tracking"}  # align excluded
    for body in BODIES:
        ch = rep[body]["changing"]["consistency"]
        assert ch["n_good"] == 1500 and ch["good_s"] == pytest.approx(30.0)
        for k in KEYS:
            assert ch["rms_over_sigma"][k] == pytest.approx(2.0, rel=1e-6), k
        assert ch["s_outside_3sigma"] == dict.fromkeys((*KEYS, "any"), 0.0)
        assert ch["s_outside_requirement"]["any"] == 0.0

        tr = rep[body]["tracking"]["consistency"]
        # 3000 estimates in [40, 100) less the gap (250) and invalid (100); the one before
        # the gap holds twice the spacing, not 5 s
        assert tr["n_good"] == 2650 and tr["good_s"] == pytest.approx(2650 * DT + DT)
        x = math.sqrt(((2650 - 50) * 4.0 + 50 * 16.0) / 2650)
        assert tr["rms_over_sigma"]["x_mm"] == pytest.approx(x, rel=1e-6)
        for k in KEYS[1:]:  # yaw included: the ±180 crossing wraps
            assert tr["rms_over_sigma"][k] == pytest.approx(2.0, rel=1e-6), k
        assert tr["s_outside_3sigma"]["x_mm"] == pytest.approx(1.0)
        assert tr["s_outside_3sigma"]["any"] == pytest.approx(1.0)
        assert tr["s_outside_3sigma"]["yaw_deg"] == 0.0
        # 4 mm: outside the Stewart's 3 mm, inside the cabin's 15 mm; the invalid 100 mm
        # and the 2σ = 0.04° yaw never count
        req = tr["s_outside_requirement"]
        assert req["x_mm"] == pytest.approx(1.0 if body == "stewart" else 0.0)
        assert req["any"] == req["x_mm"] and req["yaw_deg"] == 0.0
    md = (tmp_path / "report.md").read_text()
    assert "| RMS/σ | 2.00 | 2.00 | 2.00 | 2.00 | 2.00 | 2.00 | |" in md
    assert "| s outside 3σ | 1.0 | 0.0 | 0.0 | 0.0 | 0.0 | 0.0 | 1.0 |" in md
    assert "| s outside requirement | 1.0 | 0.0 | 0.0 | 0.0 | 0.0 | 0.0 | 1.0 |" in md
    assert json.loads((tmp_path / "report.json").read_text())["stewart"]["tracking"]["consistency"][
        "s_outside_3sigma"
    ]["any"] == pytest.approx(1.0)


def test_seven_column_estimates_still_evaluate(tmp_path: Path) -> None:
    from simulator.evaluate import evaluate

    _synthetic_run(tmp_path, seven_columns=True)
    rep = evaluate(tmp_path, figures=False)
    tr = rep["stewart"]["tracking"]
    assert tr["n"] == 2750  # every estimate, the invalid ones too: no mode to tell
    c = tr["consistency"]
    assert not c["modes_known"] and c["n_good"] == 2750
    assert all(math.isnan(v) for v in c["rms_over_sigma"].values())
    assert all(math.isnan(v) for v in c["s_outside_3sigma"].values())
    # without modes the invalid 100 mm counts: 2 s more outside the requirement
    assert c["s_outside_requirement"]["x_mm"] == pytest.approx(3.0)
    md = (tmp_path / "report.md").read_text()
    assert "no `mode` column" in md and "| RMS/σ | – | – |" in md


def test_monte_carlo_aggregates_the_consistency(tmp_path: Path) -> None:
    from simulator.evaluate import evaluate

    _synthetic_run(tmp_path)
    a = evaluate(tmp_path, figures=False)
    b = json.loads(json.dumps(a))
    b["cabin"]["tracking"]["consistency"]["rms_over_sigma"]["z_mm"] = 1.0
    b["stewart"]["tracking"]["consistency"]["s_outside_3sigma"]["any"] = 3.0
    s = monte_carlo_summary([a, b], seeds=[1, 2])
    c = s["cabin"]["tracking"]["consistency"]
    assert c["runs"] == 2
    assert c["rms_over_sigma"]["z_mm"]["mean"] == pytest.approx(1.5)
    assert c["rms_over_sigma"]["z_mm"]["min"] == 1.0
    o = s["stewart"]["tracking"]["consistency"]["s_outside_3sigma"]["any"]
    assert o["total"] == pytest.approx(4.0) and o["max"] == 3.0 and o["runs"] == 2
    assert s["per_run"][1]["stewart.tracking"]["consistency"]["s_outside_3sigma"] == 3.0
    md = monte_carlo_markdown(s, "synthetic", [1, 2])
    assert "| s outside 3σ | 2.0 (max 1.0, 2/2 runs) |" in md
    assert "4.0 (max 3.0, 2/2 runs) |" in md
