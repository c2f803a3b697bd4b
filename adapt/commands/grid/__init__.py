"""Ablation grids: ``spec`` reads a grid file and expands it into labelled cells (the cartesian
product of its settings over a base config), ``runner`` runs them in order, skipping finished cells
and recording failed ones; ``launchers`` submits the same cells as SLURM jobs through submitit
(or as local processes, its test double), with the per-cell ``resources`` the grid file and the
command line ask for, and reports each cell's state. Part of ``adapt.commands`` (layer 5): may import ``adapt.commands``,
``adapt.config`` and every layer below."""

from adapt.commands.grid.runner import cell_state, check_cells, describe, find_cell, run_grid, select_cells, show_cell
from adapt.commands.grid.spec import Cell, Grid, Outcome, TableSpec, load_grid

__all__ = [
    "Cell",
    "Grid",
    "Outcome",
    "TableSpec",
    "cell_state",
    "check_cells",
    "describe",
    "find_cell",
    "load_grid",
    "run_grid",
    "select_cells",
    "show_cell",
]
