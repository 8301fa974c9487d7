"""Tidy tables in, numbers out: the statistics (:mod:`.stats`: intervals, the one
bootstrap, the verdict rule), the per-run measures (:mod:`.measures`, with the one
definition of a full-length episode) and how a value is written (:mod:`.display`).
Nothing here simulates or imports the simulation."""
