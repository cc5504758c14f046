"""Reports: tables, figures (slices side by side) and LV polar maps (bull's-eye).

``polar`` and ``tables`` are pure numpy; ``figures`` builds matplotlib figures (Agg, no
screen) and returns them — writing the PNG is :func:`gcomreg.io.figures.save_figure`'s job.
"""
