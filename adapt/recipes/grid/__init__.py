"""Ablation grids: ``spec`` reads and expands a grid file into cells, ``runner`` runs them."""

from adapt.recipes.grid.runner import cell_state, check_cells, describe, find_cell, run_grid, select_cells, show_cell
from adapt.recipes.grid.spec import Cell, Grid, Outcome, TableSpec, load_grid

__all__ = [
    "Cell", "Grid", "Outcome", "TableSpec", "cell_state", "check_cells", "describe", "find_cell", "load_grid", "run_grid",
    "select_cells", "show_cell",
]
