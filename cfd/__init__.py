"""Incompressible Navier–Stokes CFD of the flat plate and the undulating fins (Chapter 2).

Modules: ``grid`` (half-domain structured grids, Table 2.2, TTM elliptic smoother), ``metrics``
(FV metrics, Eqs. 2.16–2.19, exact GCL), ``operators`` (numpy + numba stencils, Eqs. 2.8–2.17),
``pressure`` (pressure equation: AMG-PCG or sparse LU), ``solver`` (PISO time step, §2.3.4–2.3.5,
forces), ``blasius`` (the flat plate vs Blasius), the fins — ``fin_grid`` (flat-body grids,
Table 2.2), ``model4`` (the Model-4 body, Tables 2.1/2.3), ``fin_cases`` (the case registry),
``fin_motion`` (Eqs. 2.1–2.3 and the moving grid), ``fins`` (a run: thrust, Kx, η,
Eqs. 2.20–2.21), ``fin_sweep`` (Kx–J sweeps) —, ``plots``, ``foam`` (OpenFOAM export/import),
``validate``, ``io`` (.vts output, checkpoints).

A library: no CLI code here (that is ``squidctl/cfd_cmd.py``); it imports ``sim`` and nothing
else of ours (``tests/test_architecture.py`` checks it).  See docs/cfd.md and docs/design.md.
"""
