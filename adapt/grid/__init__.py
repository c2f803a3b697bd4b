"""Ablation grids: ``spec`` reads and expands a grid file into cells, ``runner`` runs them."""

from adapt.grid.runner import cell_state, describe, run_grid, select_cells
from adapt.grid.spec import Cell, Grid, Outcome, TableSpec, load_grid

__all__ = ["Cell", "Grid", "Outcome", "TableSpec", "cell_state", "describe", "load_grid", "run_grid", "select_cells"]
