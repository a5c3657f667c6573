"""`squidctl cfd validate`: the solver against known answers, as a user runs it (quick level),
and a failing check turns into exit 1 with one line."""

import json
import subprocess
import sys

import pytest

from cfd import validate


def test_validate_quick_passes_every_check_with_measured_values():
    p = subprocess.run([sys.executable, "-m", "squidctl", "cfd", "validate", "--format", "json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["level"] == "quick" and d["passed"] is True
    names = [c["name"] for c in d["checks"]]
    assert names == ["operator order", "free stream, moving grid", "free stream, fin grid",
                     "Stokes plate, heaving grid", "cavity 32x32, Re 100",
                     "flat plate, grid coarse"]
    by = {c["name"]: c for c in d["checks"]}
    assert 1.8 <= by["operator order"]["measured"] <= 2.2          # measured 1.89
    assert by["cavity 32x32, Re 100"]["measured"] < 0.01             # measured 0.0030
    assert by["Stokes plate, heaving grid"]["measured"] < 0.06      # measured 0.042
    assert by["flat plate, grid coarse"]["measured"] == pytest.approx(0.01348, rel=0.01)
    assert all(c["seconds"] > 0 for c in d["checks"])


def test_a_failing_check_is_exit_1_and_one_line(monkeypatch, capsys):
    from squidctl.cli import main

    def never():
        return validate.Check("always fails", "q", 1.0, "0", "< 0", False, 0.1, "test")

    monkeypatch.setitem(validate.LEVELS, "quick", (never,))
    with pytest.raises(SystemExit) as exc:
        main(["cfd", "validate", "--format", "json"])
    assert exc.value.code == 1
    out = capsys.readouterr()
    assert json.loads(out.out)["passed"] is False
    assert out.err.strip() == "squidctl: failed: 1 of 1 validation checks failed: always fails"


def test_unknown_level_is_exit_2():
    p = subprocess.run([sys.executable, "-m", "squidctl", "cfd", "validate", "--level", "nope"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "unknown --level" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
