"""Polynomial pieces, banded solver, MINCO (s = 3), time map and flatness (numpy; torch in
``e2eplan.traj.minco_torch``)."""

from e2eplan.traj import banded, flatness, minco, poly, timemap

__all__ = ["banded", "flatness", "minco", "poly", "timemap"]
