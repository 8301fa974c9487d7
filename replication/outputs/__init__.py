"""The documents: what produced the results (:mod:`.provenance`) and the Markdown report
(:mod:`.report`). The figures are :mod:`.figures` (a package, one module per kind); the
recordings are :mod:`replication.recording`."""
