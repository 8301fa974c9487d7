"""Tidy tables in, numbers out: the statistics (:mod:`.stats`: intervals, the one
bootstrap, the verdict rule), the per-run measures (:mod:`.measures`, with the one
definition of a full-length episode, of a run that learned and of the authors' moving
average), the learning curves' aggregates (:mod:`.curves`: interquartile means with
rliable's stratified-bootstrap intervals, performance profiles) and how a value is
written (:mod:`.display`). Nothing here simulates or imports the simulation."""
