"""Surface distributions (Figs. 2.16/2.17) and open-characteristics plots (Figs. 2.18-2.21)."""

import numpy as np
import pytest

from cfd.blasius import make_plate_solver
from cfd.plots import (
    SurfaceSnapshot,
    plot_fin_distributions,
    plot_open_characteristics,
    surface_snapshot,
)


def _developing_plate():
    g, s = make_plate_solver("coarse", 1.0e4, 0.02, t_ramp=0.2)
    for _ in range(15):
        s.step()
    return g, s


def test_surface_snapshot_integrates_to_the_solver_force_and_is_symmetric_on_a_flat_plate(
        tmp_path):
    g, s = _developing_plate()
    snap = surface_snapshot(s, g.X, n=4.0)
    ii, jj, kk, fv, fp = s.face_forces()
    S = s.geom.S[2][ii, jj, kk]
    area = np.sqrt((S * S).sum(axis=-1))
    total = np.zeros_like(snap.thrust)
    total[ii - ii.min(), jj - jj.min()] = area
    # thrust per area × area over the surface = −(the x force the solver integrates)
    assert np.nansum(snap.thrust * total) == pytest.approx(-(fv[0] + fp[0]).sum(), rel=1e-12)
    assert np.nanmax(snap.thrust) < 0.0  # a plate in a stream only drags
    # zero incidence: the two sides see the same pressure, to the pressure solve's tolerance
    # (1e-6 relative; measured 9e-7 of max |p| here)
    assert np.nanmax(np.abs(snap.dp)) < 1e-5 * float(np.abs(s.p).max())
    assert snap.xv.shape == (snap.dp.shape[0] + 1, snap.dp.shape[1] + 1)
    # round trip through the arrays a run stores
    back = SurfaceSnapshot.from_arrays(snap.to_arrays("s0_"), "s0_")
    assert np.array_equal(back.thrust, snap.thrust, equal_nan=True) and back.t == snap.t
    png = plot_fin_distributions([snap, back], tmp_path / "dist.png", title="plate",
                                 fin_root_y=0.2)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_open_characteristics_plot(tmp_path):
    rows = [{"J": j, "Kx": 1e-3 * (th / 30) ** 2 * (ar / 0.1) ** 3 * (1 - j / 0.7),
             "theta_deg": th, "aspect_ratio": ar, "efficiency": 0.2 + j / 4}
            for ar in (0.075, 0.1) for th in (30, 45) for j in (0.19, 0.25, 0.31, 0.38)]
    png = plot_open_characteristics(rows, tmp_path / "kxj.png", title="synthetic")
    assert png.stat().st_size > 10_000
    with pytest.raises(ValueError):
        plot_open_characteristics([], tmp_path / "none.png")
