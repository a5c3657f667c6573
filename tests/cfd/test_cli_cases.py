"""`squidctl cfd blasius` and the case runner: JSON keys, checkpoints, VTK, resume, errors."""

import json
import subprocess
import sys

import numpy as np
import typer.testing

from cfd.blasius import run_blasius
from cfd.io import load_checkpoint


def _cli(args):
    from squidctl.cli import main

    runner = typer.testing.CliRunner()
    with runner.isolation() as (out, err, *_):
        try:
            main(args)
            code = 0
        except SystemExit as exc:
            code = exc.code
        return code, out.getvalue().decode(), err.getvalue().decode()


def test_blasius_json_checkpoint_and_vts(tmp_path):
    code, out, err = _cli(["cfd", "blasius", "--grid", "coarse", "--t-end", "1.5", "--format",
                           "json", "--out", str(tmp_path), "--vtk-every", "75",
                           "--plot", str(tmp_path / "cf.png")])
    assert code == 0, err
    data = json.loads(out)
    for key in ("friction_coefficient", "blasius", "blasius_te", "error_vs_blasius_te_pct",
                "grid", "cells", "steps", "wall_time_s"):
        assert key in data
    assert data["grid"] == "coarse" and data["cells"] == 1344 and data["steps"] == 150
    assert data["blasius"] == 1.328 / 100
    assert abs(data["blasius_te"] - 0.014121) < 1e-6
    # still in the start-up transient at t = 1.5: friction above the steady value, finite
    assert 0.0135 < data["friction_coefficient"] < 0.03
    assert (tmp_path / "checkpoint.npz").exists()
    assert sorted(p.name for p in tmp_path.glob("*.vts")) == [
        "flow_000075.vts", "flow_000150.vts", "flow_final.vts"]
    assert (tmp_path / "cf.png").stat().st_size > 10_000
    head = (tmp_path / "flow_final.vts").read_bytes()[:400]
    assert b"StructuredGrid" in head


def test_resume_is_bit_identical_to_an_unbroken_run(tmp_path):
    whole = run_blasius("coarse", t_end=1.2, out_dir=tmp_path / "a", checkpoint_every=40)
    part = run_blasius("coarse", t_end=1.2, out_dir=tmp_path / "b", checkpoint_every=40,
                       max_steps=70)                       # "stopped" after 70 steps
    assert part.steps == 70
    rest = run_blasius("coarse", t_end=1.2, out_dir=tmp_path / "b", checkpoint_every=40,
                       resume=True)
    assert rest.steps == whole.steps == 120
    assert rest.friction_coefficient == whole.friction_coefficient
    a, b = load_checkpoint(tmp_path / "a" / "checkpoint.npz"), load_checkpoint(tmp_path / "b" / "checkpoint.npz")
    assert np.array_equal(a["u"], b["u"]) and np.array_equal(a["p"], b["p"])
    assert np.array_equal(a["hist_cf"], b["hist_cf"])


def test_bad_input_is_one_line_exit_2(tmp_path):
    for args, word in ((["--grid", "huge"], "unknown grid"), (["--re", "-5"], "--re"),
                       (["--resume", "--out", str(tmp_path)], "--resume")):
        r = subprocess.run([sys.executable, "-m", "squidctl", "cfd", "blasius", *args],
                           capture_output=True, text=True)
        code, err = r.returncode, r.stderr
        assert code == 2
        assert word in err and err.count("\n") == 1


def test_cfd_help_is_light():
    """`squidctl --help` must not import numpy/numba through the cfd sub-app."""
    code = ("import sys; from squidctl import cli; "
            "print('numba' in sys.modules, 'cfd.solver' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["False", "False"]
