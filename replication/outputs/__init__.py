"""The documents: what produced the results (:mod:`.provenance`) and the Markdown report
(:mod:`.report`). Figures and recordings are :mod:`replication.figures` and
:mod:`replication.recording`."""
