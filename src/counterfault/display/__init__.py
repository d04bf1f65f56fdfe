"""How a result shows itself in a notebook: short text, HTML tables and matplotlib figures.

Functions over result data, duck-typed (python-control's pattern: the plotting module imports
no result type), so the result classes of every layer can call them and ``counterfault.report``
(which writes files for the CLI) builds on them.  Nothing here imports another part of
counterfault; matplotlib is imported only when a figure is drawn, and never through pyplot:
a figure is a :class:`matplotlib.figure.Figure`, so no call changes the session's backend.
"""
