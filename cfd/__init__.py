"""Incompressible Navier–Stokes CFD of the flat plate and (next) the undulating fins (Chapter 2).

Modules: ``grid`` (half-domain structured grids, Table 2.2, TTM elliptic smoother), ``metrics``
(FV metrics, Eqs. 2.16–2.19, exact GCL), ``operators`` (numpy + numba stencils, Eqs. 2.8–2.17),
``pressure`` (pressure equation: AMG-PCG or sparse LU), ``solver`` (PISO time step, §2.3.4–2.3.5,
forces), ``cases`` (flat plate vs Blasius), ``io`` (.vts output, checkpoints).  A library: no
CLI code here (that is ``squidctl/cfd_cmd.py``); it may import ``sim`` only.  See docs/cfd.md.
"""
