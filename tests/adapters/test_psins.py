"""PSINS text SIMU reader: header, scales, bad rows counted and skipped."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from adapters.psins import ARCSEC, is_psins_text, read_psins

HEAD = """% PSINS-format SIMU log file.
%  comment
0.0 0.0 -90.6 0.0 0.0 0.0
34.246048 108.909664 380.000 0.0 10.0 9.780327
0.1 0.1 0.1 125.0 125.0 125.0
"""


def test_reads_counts_in_si(tmp_path: Path) -> None:
    p = tmp_path / "x.imu"
    p.write_text(HEAD + "0 0 2 0 0 80\n10 -5 7 1 2 80\nnot a row\n1 2 3\n3 3 3 3 3 3\n")
    r = read_psins(p)
    assert is_psins_text(p)
    assert r.dropped == {"not_numeric": 1, "bad_row": 1}
    assert len(r.t) == 3 and r.t[0] == pytest.approx(0.01) and r.dt == pytest.approx(0.01)
    assert r.dtheta[1, 0] == pytest.approx(10 * 0.1 * ARCSEC)
    assert r.dtheta[1, 1] == pytest.approx(-5 * 0.1 * math.pi / 180 / 3600)
    assert r.dvel[0, 2] == pytest.approx(80 * 125e-6 * 9.780327)
    assert r.att0_deg == (0.0, 0.0, -90.6)
    s = r.samples()
    assert len(s) == 3 and s[2].dtheta[0] == pytest.approx(3 * 0.1 * ARCSEC)


def test_not_psins(tmp_path: Path) -> None:
    p = tmp_path / "y.txt"
    p.write_text('{"capture": 1}\n')
    assert not is_psins_text(p)
    with pytest.raises(ValueError):
        read_psins(p)
