"""Figures (matplotlib), called only from the I/O edge (studies, CLI, notebooks).

One module per family: `dynamics` (the dynamics paper's Figs. 6-8, 10-11, 13-18), `maps` (workspace maps,
acc. Fig. 9) and `accuracy` (the accuracy study, acc. Figs. 9-13); `style` holds what they share (output
format and resolution, `save`, the finite data points each panel drew). The CLI selects the
non-interactive Agg backend; importing this package leaves the backend alone (so notebooks keep inline
figures).
"""

from .accuracy import accuracy_figures, helix_figure, omega_figure, planes_figure
from .dynamics import dynamics_figures
from .maps import map_figures
from .style import FigureOptions, drawn_counts, save, save_counted

__all__ = [
    "FigureOptions", "accuracy_figures", "drawn_counts", "dynamics_figures", "helix_figure", "map_figures",
    "omega_figure", "planes_figure", "save", "save_counted",
]
